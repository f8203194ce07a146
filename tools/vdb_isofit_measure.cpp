// vdb_isofit_measure: measures the foundation stages (pyramid, distance fields by method) against
// openvdb::tools::volumeToMesh on the same grid, and the distance methods' accuracy against the analytic
// distance. Not part of the test suite (no timing assertions anywhere); used for the README's numbers.
//
//   vdb_isofit_measure [N=256]
//
// Volumes: (1) "dense": an N^3 CT-like fog volume with EVERY voxel active (air stored as 0), a vessel
// (spherical bowl, 3-voxel wall) inside; (2) "shell": a sparse level set of a thin hollow sphere (3-voxel
// wall) in N^3.
#include "vdb_isofit/distance.h"
#include "vdb_isofit/pyramid.h"
#include "vdb_isofit/volume.h"

#include <openvdb/tools/Prune.h>
#include <openvdb/tools/SignedFloodFill.h>
#include <openvdb/tools/VolumeToMesh.h>
#include <openvdb/tree/LeafManager.h>
#include <tbb/parallel_for.h>
#include <tbb/tick_count.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <random>

using namespace vdb_isofit;

namespace {

double now_minus(tbb::tick_count t) { return (tbb::tick_count::now() - t).seconds(); }

struct Case
{
    const char* name;
    std::function<double(const Vec3&)> sdf;  // index units (h = 1)
    openvdb::FloatGrid::Ptr grid;
    double iso;
};

openvdb::FloatGrid::Ptr dense_fog(int N, const std::function<double(const Vec3&)>& sdf)
{
    auto g = openvdb::FloatGrid::create(0.0f);
    g->setGridClass(openvdb::GRID_FOG_VOLUME);
    g->setName("density");
    // Fill leaf by leaf in parallel: every voxel active (a dense scan).
    g->tree().fill(openvdb::CoordBBox(openvdb::Coord(0), openvdb::Coord(N - 1)), 0.0f, true);
    g->tree().voxelizeActiveTiles();
    openvdb::tree::LeafManager<openvdb::FloatTree> leaves(g->tree());
    leaves.foreach([&](openvdb::FloatTree::LeafNodeType& leaf, size_t) {
        for (auto it = leaf.beginValueOn(); it; ++it) {
            const openvdb::Coord c = it.getCoord();
            const double d = sdf(Vec3(c.x(), c.y(), c.z()));
            it.setValue(float(std::clamp(500.0 - 250.0 * d, 0.0, 1000.0)));  // 2-voxel linear ramp
        }
    });
    return g;
}

openvdb::FloatGrid::Ptr sparse_ls(int N, const std::function<double(const Vec3&)>& sdf)
{
    auto g = openvdb::FloatGrid::create(3.0f);
    g->setGridClass(openvdb::GRID_LEVEL_SET);
    g->tree().fill(openvdb::CoordBBox(openvdb::Coord(0), openvdb::Coord(N - 1)), 3.0f, true);
    g->tree().voxelizeActiveTiles();
    openvdb::tree::LeafManager<openvdb::FloatTree> leaves(g->tree());
    leaves.foreach([&](openvdb::FloatTree::LeafNodeType& leaf, size_t) {
        for (auto it = leaf.beginValueOn(); it; ++it) {
            const openvdb::Coord c = it.getCoord();
            const double d = sdf(Vec3(c.x(), c.y(), c.z()));
            if (std::abs(d) < 3.0) it.setValue(float(d));
            else { it.setValue(d < 0 ? -3.0f : 3.0f); it.setValueOff(); }
        }
    });
    openvdb::tools::pruneInactive(g->tree());
    openvdb::tools::signedFloodFill(g->tree());
    return g;
}

} // namespace

int main(int argc, char** argv)
{
    openvdb::initialize();
    const int N = argc > 1 ? std::atoi(argv[1]) : 256;
    const Vec3 c(0.5 * N);
    const double R = 0.5 * N - 6.0;
    // Vessel: cut hollow sphere, mid radius, wall 3, open above z = c + 0.5 R.
    auto vessel = [c, R](const Vec3& p0) {
        const Vec3 p = p0 - c;
        const double r = R - 1.5, h = 0.5 * R, t = 1.5, w = std::sqrt(r * r - h * h);
        const double qx = std::hypot(p[0], p[1]), qy = p[2];
        return ((h * qx < w * qy) ? std::hypot(qx - w, qy - h) : std::abs(std::hypot(qx, qy) - r)) - t;
    };
    auto shell = [c, R](const Vec3& p0) { return std::abs((p0 - c).length() - (R - 1.5)) - 1.5; };

    std::vector<Case> cases;
    {
        tbb::tick_count t = tbb::tick_count::now();
        cases.push_back({"dense-vessel", vessel, dense_fog(N, vessel), 500.0});
        cases.push_back({"shell-levelset", shell, sparse_ls(N, shell), 0.0});
        std::printf("generated volumes in %.2f s\n", now_minus(t));
    }
    for (const Case& cs : cases) {
        std::printf("\n== %s: %d^3, %zu active voxels\n", cs.name, N, size_t(cs.grid->activeVoxelCount()));
        VolumeOptions vo;
        vo.iso = cs.iso;
        tbb::tick_count t = tbb::tick_count::now();
        const Volume vol = make_volume(cs.grid, vo);
        std::printf("make_volume (normalize)        %7.3f s\n", now_minus(t));

        t = tbb::tick_count::now();
        {
            std::vector<openvdb::Vec3s> pts;
            std::vector<openvdb::Vec3I> tris;
            std::vector<openvdb::Vec4I> quads;
            openvdb::tools::volumeToMesh(*cs.grid, pts, tris, quads, cs.iso, 0.0);
            std::printf("volumeToMesh (input, level 0)  %7.3f s  (%zu points, %zu quads)\n", now_minus(t), pts.size(),
                        quads.size());
        }
        PyramidOptions po;
        po.levels = 4;
        t = tbb::tick_count::now();
        const Pyramid fixed = build_pyramid(vol.phi, po);
        std::printf("pyramid, 4 levels (no guard)   %7.3f s  voxels:", now_minus(t));
        for (size_t n : fixed.stats.activeVoxels) std::printf(" %zu", n);
        std::printf("\n");
        t = tbb::tick_count::now();
        const Pyramid autoPyr = build_pyramid(vol.phi);
        std::printf("pyramid, automatic             %7.3f s  (guard %.3f s) -> %d levels: %s\n", now_minus(t),
                    autoPyr.stats.secondsGuard, autoPyr.stats.levels, autoPyr.stats.reason.c_str());

        for (DistanceMethod m : {DistanceMethod::FastSweeping, DistanceMethod::NewtonBand, DistanceMethod::FootTransfer,
                                  DistanceMethod::Local}) {
            for (double band : {3.0, 2.0}) {
                if (m == DistanceMethod::Local && band == 2.0) continue;
                DistanceOptions dopt;
                dopt.method = m;
                dopt.bandVoxels = band;
                DistanceStats ds;
                const auto fields = build_distance_fields(fixed.levels, dopt, &ds);
                // Accuracy at level 0 against the analytic distance, at random points with |sdf| < 2 voxels
                // (the fit's range), and the cost of 1M queries.
                std::mt19937 rng(5);
                std::uniform_real_distribution<double> u(0.0, double(N));
                std::vector<Vec3> pts;
                while (pts.size() < 200000) {
                    const Vec3 p(u(rng), u(rng), u(rng));
                    if (std::abs(cs.sdf(p)) < 2.0) pts.push_back(p);
                }
                std::vector<double> err(pts.size());
                const tbb::tick_count tq = tbb::tick_count::now();
                tbb::parallel_for(tbb::blocked_range<size_t>(0, pts.size()), [&](const tbb::blocked_range<size_t>& r) {
                    const auto smp = fields[0].sampler();
                    for (size_t i = r.begin(); i != r.end(); ++i) err[i] = std::abs(smp.distance(pts[i]) - cs.sdf(pts[i]));
                });
                const double tQuery = now_minus(tq);
                double mean = 0, mx = 0;
                for (double e : err) { mean += e; mx = std::max(mx, e); }
                mean /= double(err.size());
                std::printf("distance %-13s band %.0f: %7.3f s all levels (l0 %.3f s, %zu band voxels); "
                            "|err| mean %.4f max %.4f voxels; %.2f us/query (200k queries, %.3f s)\n",
                            ds.method.c_str(), band, ds.secondsTotal, ds.seconds[0], ds.bandVoxels[0], mean, mx,
                            1e6 * tQuery / double(pts.size()), tQuery);
            }
        }
    }
    return 0;
}
