// The random-volume soak (soak.h). Shapes come from helpers.h where they exist (blob, hollow sphere, vessel,
// sphere, torus); the plate with holes, the pair across a gap and the noise are composed here from exact
// SDFs so that each case's thin feature has a known width in voxels.
#include "soak.h"

#include "helpers.h"

#include "vdb_isofit/fit.h"
#include "vdb_isofit/volume.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <exception>
#include <random>
#include <sstream>

namespace vdb_isofit::test {

namespace {

using Rng = std::mt19937_64;

double uniform(Rng& rng, double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); }
int uniform_int(Rng& rng, int lo, int hi) { return std::uniform_int_distribution<int>(lo, hi)(rng); }

std::string fmt(double v)
{
    char b[32];
    std::snprintf(b, sizeof b, "%.4g", v);
    return b;
}

/// Exact SDF of an axis-aligned box of half extents `b` centred at the origin.
double box_sdf(const Vec3& p, const Vec3& b)
{
    const Vec3 q(std::abs(p.x()) - b.x(), std::abs(p.y()) - b.y(), std::abs(p.z()) - b.z());
    const Vec3 o(std::max(q.x(), 0.0), std::max(q.y(), 0.0), std::max(q.z(), 0.0));
    return o.length() + std::min(std::max({q.x(), q.y(), q.z()}), 0.0);
}

/// A plate (thickness `t`, half width `R`) pierced along z by `holes` cylinders (radius in [rMin, rMax]),
/// kept apart by at least `apart` between their rims and from the plate's border: genus = holes.
TestShape plate_with_holes(Rng& rng, double R, double t, int holes, double rMin, double rMax, double apart,
                           std::string& desc)
{
    std::vector<std::array<double, 3>> cyl; // x, y, radius
    for (int tries = 0; int(cyl.size()) < holes && tries < 1000; ++tries) {
        const double r = uniform(rng, rMin, rMax);
        const double x = uniform(rng, -R + r + apart, R - r - apart), y = uniform(rng, -R + r + apart, R - r - apart);
        bool ok = true;
        for (const auto& c : cyl) ok = ok && std::hypot(x - c[0], y - c[1]) >= r + c[2] + apart;
        if (ok) cyl.push_back({x, y, r});
    }
    TestShape s;
    s.name = "plate";
    const Vec3 half(R, R, 0.5 * t);
    s.sdf = [cyl, half](const Vec3& p) {
        double d = box_sdf(p, half);
        for (const auto& c : cyl) d = std::max(d, c[2] - std::hypot(p.x() - c[0], p.y() - c[1]));
        return d;
    };
    s.bounds = openvdb::BBoxd(-half, half);
    s.components = 1;
    s.eulerCharacteristic = 2 - 2 * int(cyl.size());
    desc += "plate t=" + fmt(t) + " holes=" + std::to_string(cyl.size()) + " r=";
    for (const auto& c : cyl) desc += fmt(c[2]) + ",";
    return s;
}

/// Two spheres whose surfaces are `gap` apart along a random direction: two components.
TestShape sphere_pair(Rng& rng, double R, double gap, std::string& desc)
{
    const double ra = R * uniform(rng, 0.35, 0.5), rb = R * uniform(rng, 0.3, 0.5);
    Vec3 dir(uniform(rng, -1, 1), uniform(rng, -1, 1), uniform(rng, -1, 1));
    dir = dir.length() > 1e-3 ? dir.unit() : Vec3(1, 0, 0);
    const Vec3 a = -dir * (0.5 * (ra + rb + gap)) + dir * (0.5 * (ra - rb)), b = a + dir * (ra + rb + gap);
    TestShape s;
    s.name = "pair";
    s.sdf = [a, b, ra, rb](const Vec3& p) { return std::min((p - a).length() - ra, (p - b).length() - rb); };
    s.bounds = openvdb::BBoxd(a - Vec3(ra), a + Vec3(ra));
    s.bounds.expand(b - Vec3(rb));
    s.bounds.expand(b + Vec3(rb));
    s.components = 2;
    s.eulerCharacteristic = 4;
    desc += "pair gap=" + fmt(gap) + " r=" + fmt(ra) + "," + fmt(rb);
    return s;
}

/// `base` plus smooth noise (six plane waves of wavelength 4..12 voxels, total amplitude `smooth`) and
/// per-sample white noise of amplitude `white` (a hash of the sample position: sdf is only evaluated at
/// voxel centres, so it is independent per voxel). Topology is then whatever MC of phi^0 says.
TestShape add_noise(Rng& rng, TestShape base, double h, double smooth, double white)
{
    struct Wave { Vec3 k; double phase, amp; };
    std::vector<Wave> waves;
    for (int i = 0; i < 6; ++i) {
        Vec3 d(uniform(rng, -1, 1), uniform(rng, -1, 1), uniform(rng, -1, 1));
        d = d.length() > 1e-3 ? d.unit() : Vec3(0, 0, 1);
        waves.push_back({d * (2 * M_PI / (uniform(rng, 4.0, 12.0) * h)), uniform(rng, 0, 2 * M_PI), smooth / 6});
    }
    const uint64_t salt = rng();
    const double q = 1e-3 * h;
    auto sdf = base.sdf;
    base.sdf = [sdf, waves, white, salt, q](const Vec3& p) {
        double d = sdf(p);
        for (const auto& w : waves) d += w.amp * std::sin(w.k.dot(p) + w.phase);
        if (white > 0) {
            uint64_t x = salt;
            for (int a = 0; a < 3; ++a) {
                x ^= uint64_t(std::llround(p[a] / q)) + 0x9e3779b97f4a7c15ull + (x << 6) + (x >> 2);
                x *= 0xbf58476d1ce4e5b9ull;
                x ^= x >> 31;
            }
            d += white * (double(x >> 11) * 0x1.0p-53 * 2.0 - 1.0);
        }
        return d;
    };
    const double pad = smooth + white;
    base.bounds = openvdb::BBoxd(base.bounds.min() - Vec3(pad), base.bounds.max() + Vec3(pad));
    base.components = -1;
    base.name += "+noise";
    return base;
}

TestShape translated(TestShape s, const Vec3& c)
{
    auto sdf = s.sdf;
    s.sdf = [sdf, c](const Vec3& p) { return sdf(p - c); };
    s.bounds = openvdb::BBoxd(s.bounds.min() + c, s.bounds.max() + c);
    return s;
}

} // namespace

SoakCase make_soak_case(uint64_t seed)
{
    Rng rng(seed * 0x9e3779b97f4a7c15ull + 0x632be59bd9b4e019ull);
    SoakCase c;
    c.seed = seed;
    std::ostringstream d;

    // Voxel size log-uniform over the test suite's range (0.005 .. 3.7); anisotropy on a third of the cases
    // (spacing ratios up to 1.8); rotation on half; translation up to 20 voxels.
    const double h = std::exp(uniform(rng, std::log(0.005), std::log(3.7)));
    Vec3 s(1.0);
    if (uniform(rng, 0, 1) < 1.0 / 3.0) s = Vec3(1.0, uniform(rng, 1.0, 1.8), uniform(rng, 1.0, 1.8));
    const double hmax = h * std::max({s.x(), s.y(), s.z()});
    auto xform = openvdb::math::Transform::createLinearTransform(1.0);
    xform->preScale(s * h);
    const bool rotate = uniform(rng, 0, 1) < 0.5;
    Vec3 angles(0.0);
    if (rotate) {
        angles = Vec3(uniform(rng, 0, 2 * M_PI), uniform(rng, 0, 2 * M_PI), uniform(rng, 0, 2 * M_PI));
        xform->postRotate(angles.x(), openvdb::math::X_AXIS);
        xform->postRotate(angles.y(), openvdb::math::Y_AXIS);
        xform->postRotate(angles.z(), openvdb::math::Z_AXIS);
    }
    const Vec3 shift(uniform(rng, -20, 20) * h, uniform(rng, -20, 20) * h, uniform(rng, -20, 20) * h);
    xform->postTranslate(shift);

    // The object spans `across` voxels of the finest spacing (radius R world units).
    const int across = uniform_int(rng, 20, 44);
    const double R = 0.5 * across * h;
    const int kind = uniform_int(rng, 0, 4);
    std::string desc;
    TestShape shape;
    switch (kind) {
    case 0: {
        const int count = uniform_int(rng, 2, 9);
        shape = blob_shape(unsigned(rng()), count, R / 1.05);
        desc = "blobs n=" + std::to_string(count);
        break;
    }
    case 1: {
        const int base = uniform_int(rng, 0, 2);
        TestShape b = base == 0 ? sphere_shape(0.8 * R)
                                : base == 1 ? torus_shape(0.6 * R, std::max(0.25 * R, 2.5 * hmax))
                                            : blob_shape(unsigned(rng()), 5, R / 1.05);
        const double smooth = uniform(rng, 0.2, 1.0) * hmax, white = uniform(rng, 0.0, 0.3) * hmax;
        shape = add_noise(rng, b, hmax, smooth, white);
        desc = b.name + "+noise smooth=" + fmt(smooth / hmax) + "vx white=" + fmt(white / hmax) + "vx";
        break;
    }
    case 2: {
        const double wall = uniform(rng, 1.5, 3.0) * hmax;
        if (uniform(rng, 0, 1) < 0.5) {
            shape = hollow_sphere_shape(0.9 * R, 0.9 * R - wall);
            desc = "hollow sphere wall=" + fmt(wall / hmax) + "vx";
        } else {
            const double cut = uniform(rng, -0.5, 0.6) * R;
            shape = vessel_shape(0.9 * R - wall, wall, cut);
            desc = "vessel wall=" + fmt(wall / hmax) + "vx cut=" + fmt(cut / R) + "R";
        }
        break;
    }
    case 3: shape = sphere_pair(rng, R, uniform(rng, 1.0, 3.0) * hmax, desc); break;
    default:
        shape = plate_with_holes(rng, 0.9 * R, uniform(rng, 3.0, 8.0) * hmax, uniform_int(rng, 1, 3),
                                 1.0 * hmax, 2.5 * hmax, 2.0 * hmax, desc);
        break;
    }
    const Vec3 centre = xform->indexToWorld(Vec3(uniform(rng, -3, 3), uniform(rng, -3, 3), uniform(rng, -3, 3)));
    shape = translated(shape, centre);

    const bool fog = uniform(rng, 0, 1) < 0.5;
    if (fog) {
        const double ramp = uniform(rng, 1.0, 3.0);
        c.iso = std::round(uniform(rng, 300.0, 700.0));
        c.grid = make_fog_grid(shape, xform, float(c.iso), 1000.0f, ramp);
        d << "fog iso=" << c.iso << " ramp=" << fmt(ramp) << "vx";
    } else {
        c.grid = make_level_set_grid(shape, xform, 3.0);
        d << "level set";
    }
    d << " | " << desc << " | h=" << fmt(h);
    if (s != Vec3(1.0)) d << " aniso=1x" << fmt(s.y()) << "x" << fmt(s.z());
    if (rotate) d << " rot=" << fmt(angles.x()) << "," << fmt(angles.y()) << "," << fmt(angles.z());
    d << " across=" << across;
    c.description = d.str();
    return c;
}

SignificantTopology significant_topology(const Mesh& mesh, double speckFraction)
{
    const MeshTopology topo = mesh_topology(mesh);
    std::vector<long> V(topo.components, 0), E(topo.components, 0), F(topo.components, 0);
    std::vector<double> area(topo.components, 0.0);
    std::vector<int> compOfVertex(mesh.vertexCount(), -1);
    std::vector<std::pair<uint64_t, int>> edges;
    edges.reserve(3 * mesh.triangleCount());
    double total = 0.0;
    for (size_t t = 0; t < mesh.triangleCount(); ++t) {
        const Tri& tri = mesh.triangles[t];
        const int c = topo.componentOfTriangle[t];
        ++F[c];
        const double a = 0.5 * (mesh.points[tri[1]] - mesh.points[tri[0]]).cross(mesh.points[tri[2]] - mesh.points[tri[0]]).length();
        area[c] += a;
        total += a;
        for (int k = 0; k < 3; ++k) {
            if (compOfVertex[tri[k]] < 0) {
                compOfVertex[tri[k]] = c;
                ++V[c];
            }
            const uint64_t u = uint64_t(tri[k]), w = uint64_t(tri[(k + 1) % 3]);
            edges.emplace_back((std::min(u, w) << 32) | std::max(u, w), c);
        }
    }
    std::sort(edges.begin(), edges.end());
    for (size_t i = 0; i < edges.size(); ++i)
        if (i == 0 || edges[i].first != edges[i - 1].first) ++E[edges[i].second];
    SignificantTopology r;
    for (int c = 0; c < topo.components; ++c) {
        if (area[c] < speckFraction * total) {
            ++r.specks;
            continue;
        }
        ++r.components;
        r.genus += int((2 - (V[c] - E[c] + F[c])) / 2);
    }
    return r;
}

Volume soak_volume(const SoakCase& c)
{
    VolumeOptions vo;
    vo.iso = c.iso;
    return make_volume(c.grid, vo);
}

SoakResult run_soak_case(const SoakCase& c, const std::function<void(const std::string&)>& progress, Mesh* meshOut)
{
    SoakResult r;
    try {
        const Volume vol = soak_volume(c);

        // Reference: full-resolution marching cubes of phi^0 (the input's side, volume.h), quads split.
        const IsoPolygons mc = marching_cubes(*vol.phi, 0.0);
        Mesh ref;
        for (const auto& p : mc.points) ref.points.emplace_back(p[0], p[1], p[2]);
        for (const auto& t : mc.triangles) ref.triangles.push_back(Tri{int(t[0]), int(t[1]), int(t[2])});
        for (const auto& q : mc.quads) {
            ref.triangles.push_back(Tri{int(q[0]), int(q[1]), int(q[2])});
            ref.triangles.push_back(Tri{int(q[0]), int(q[2]), int(q[3])});
        }
        r.mc = significant_topology(ref);
        r.mcTriangles = ref.triangleCount();

        ExtractOptions eo;
        eo.fit.progress = progress;
        const FitResult fit = extract(vol, eo);
        const Mesh& m = fit.mesh;
        if (meshOut) *meshOut = m;
        r.path = fit.stats.path;
        r.pathReason = fit.stats.pathReason;
        r.foldedBeforeRepair = fit.stats.foldedEdgesBeforeRepair;
        r.foldedAfterRepair = fit.stats.foldedEdgesAfterRepair;
        r.triangles = m.triangleCount();
        r.levels = fit.stats.levels;
        r.maxErrorVoxels = fit.stats.error.maxVoxels;
        r.out = significant_topology(m);
        std::ostringstream why;
        const ValidationReport rep = validate(m);
        if (m.triangleCount() == 0)
            why << "empty mesh";
        else if (!rep.ok())
            why << "invalid mesh: " << rep.message;
        else if (!(enclosed_volume(m) > 0.0))
            why << "enclosed volume " << enclosed_volume(m) << " <= 0 (inward)";
        else if (r.out.components != r.mc.components || r.out.genus != r.mc.genus)
            why << "topology: " << r.out.components << " significant component(s) of total genus " << r.out.genus
                << " vs MC's " << r.mc.components << " of genus " << r.mc.genus;
        else if (!(r.maxErrorVoxels <= 1.0))
            why << "max error " << r.maxErrorVoxels << " voxels > 1";
        r.failure = why.str();
    } catch (const std::exception& e) {
        r.failure = std::string("exception: ") + e.what();
    }
    r.ok = r.failure.empty();
    return r;
}

} // namespace vdb_isofit::test
