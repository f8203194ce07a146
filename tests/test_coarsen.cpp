#include "helpers.h"

#include "vdb_isofit/base_mesh.h"
#include "vdb_isofit/coarsen.h"
#include "vdb_isofit/decimate.h"
#include "vdb_isofit/errors.h"

#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>

using namespace vdb_isofit;
using namespace vdb_isofit::test;

TEST_CASE("coarsen_base_mesh keeps topology, stays within its error bound and coarsens", "[coarsen]")
{
    const double h = 1.0;
    std::vector<TestShape> shapes = {sphere_shape(14.0),
                                     torus_shape(14.0, 12.75), // hole radius 1.25 voxels: closed at level 1
                                     hollow_sphere_shape(12.0, 10.5)};
    shapes[1].name = "torus with a thin hole";
    shapes[2].name = "thin shell";
    for (const TestShape& shape : shapes) {
        auto phi = make_level_set_grid(shape, h);
        Mesh m = extract_base_mesh(*phi);
        decimate(m, {});
        const MeshTopology before = mesh_topology(m);
        CoarsenOptions opt;
        const CoarsenStats st = coarsen_base_mesh(m, *phi, opt);
        INFO(shape.name << ": " << st.trianglesBefore << " -> " << st.trianglesAfter << ", " << st.collapses
                    << " collapses, refused link " << st.rejectedLink << " shape " << st.rejectedShape
                    << " error " << st.rejectedError);
        const ValidationReport rep = validate(m); // with geometry: no degenerate or folded triangles
        INFO(rep.message);
        CHECK(rep.ok());
        const MeshTopology after = mesh_topology(m);
        CHECK(after.components == before.components);
        CHECK(after.euler == before.euler);
        CHECK(st.trianglesAfter == m.triangleCount());
        CHECK(st.trianglesBefore - st.trianglesAfter == 2 * st.collapses);
        CHECK(st.trianglesAfter * 3 < st.trianglesBefore);
        // the error bound, checked with the analytic distance at every centroid (phi of a level set is the
        // distance up to interpolation, so allow a small margin over the first-order bound)
        double worst = 0.0;
        for (const Tri& t : m.triangles)
            worst = std::max(worst, std::abs(shape.sdf((m.points[t[0]] + m.points[t[1]] + m.points[t[2]]) / 3.0)));
        CHECK(worst <= opt.maxErrorVoxels * h + 0.05 * h);
        // no edge longer than the bound
        double longest = 0.0;
        for (const Tri& t : m.triangles)
            for (int k = 0; k < 3; ++k) longest = std::max(longest, (m.points[t[k]] - m.points[t[(k + 1) % 3]]).length());
        CHECK(longest <= opt.maxEdgeVoxels * h + 1e-9);
    }
}

TEST_CASE("coarsen_base_mesh: tighter error bounds keep more triangles, bad options throw", "[coarsen]")
{
    auto phi = make_level_set_grid(torus_shape(14.0, 12.75), 1.0);
    Mesh base = extract_base_mesh(*phi);
    Mesh loose = base, tight = base;
    CoarsenOptions lo, ti;
    lo.maxErrorVoxels = 0.5;
    ti.maxErrorVoxels = 0.05;
    coarsen_base_mesh(loose, *phi, lo);
    coarsen_base_mesh(tight, *phi, ti);
    CHECK(tight.triangleCount() > loose.triangleCount());
    CHECK(mesh_topology(tight).genus == 1);
    CHECK(mesh_topology(loose).genus == 1);
    CoarsenOptions bad;
    bad.maxEdgeVoxels = 1.0; // below the target
    CHECK_THROWS_AS(coarsen_base_mesh(base, *phi, bad), OptionError);
    bad = CoarsenOptions();
    bad.maxErrorVoxels = 0.0;
    CHECK_THROWS_AS(coarsen_base_mesh(base, *phi, bad), OptionError);
}
