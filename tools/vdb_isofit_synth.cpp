// vdb_isofit_synth: the benchmark's synthetic volumes, CT-like (issue 4).
//
//   vdb_isofit_synth CASE OUTPUT.vdb [--size N] [--noise SIGMA] [--blur SIGMA] [--seed K] [--quiet]
//   vdb_isofit_synth mesh OUTPUT.vdb --mesh FILE --voxel H [--scale S] [--level-set] [--band W] [...]
//   CASE: shell  thin spherical shell, mid radius 40, wall 3 (world units; default 128^3, voxel 1)
//         torus  solid torus R 30, r 10, tilted 30 deg about x and 20 deg about y (default 128^3, voxel 1)
//         vessel amphora-like open vessel of revolution, wall 3, closed bottom, open rounded rim, in a box of
//                256 world units (default 256^3, voxel 1; --size 512 gives the same vessel at voxel 0.5)
//   CASE: mesh   a closed triangle mesh (--mesh FILE.{off,ply,obj}, scaled by --scale) at voxel --voxel (world
//                units), made with OpenVDB's tools::meshToLevelSet: with --level-set a narrow-band level set
//                (grid "surface", iso 0, half width --band voxels); otherwise a CT-like fog volume made from
//                the same signed distance: material 1000 inside, air 0, blurred and noisy as below (iso 500)
//
// Every case is a dense FloatGrid "density" (class fog volume), CT-like: material 1000, air 0, blurred by a
// Gaussian of --blur voxels of the 256/128 case (default 1; the blur is applied analytically to the
// distance to the object's boundary, exact for a planar wall), plus Gaussian noise of --noise (default 20,
// i.e. 2% of the contrast) from a counter-based generator seeded by --seed (default 1): the value of a
// voxel depends only on its coordinates and the seed, so the file is the same for any thread count.
// Metadata: float "iso_value" = 500, string "synth_case", and the parameters. Written to a temporary file
// in the output's directory, then renamed. Exit status 0, 2 on usage errors, 1 on other errors.
#include "cli_args.h"
#include "vdb_isofit/output_file.h"
#include "vdb_isofit/vdb_io.h"

#include <openvdb/openvdb.h>
#include <openvdb/tools/MeshToVolume.h>
#include <openvdb/tree/LeafManager.h>

#include "vdb_isofit/mesh.h"
#include "vdb_isofit/mesh_io.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <sstream>
#include <string>
#include <unistd.h>
#include <vector>

namespace {

const char* kUsage =
    "usage: vdb_isofit_synth CASE OUTPUT.vdb [--size N] [--noise SIGMA] [--blur SIGMA] [--seed K] [--quiet]\n"
    "       vdb_isofit_synth mesh OUTPUT.vdb --mesh FILE --voxel H [--scale S] [--level-set] [--band W]\n"
    "  CASE     shell | torus | vessel | mesh\n"
    "  --mesh   (mesh) a closed triangle mesh, .off/.ply/.obj, in its own units\n"
    "  --scale  (mesh) multiply the mesh's coordinates by S > 0 first (default 1)\n"
    "  --voxel  (mesh) voxel size in world units (after --scale), > 0\n"
    "  --level-set (mesh) write the narrow-band level set (iso 0) instead of the CT-like fog volume\n"
    "  --band   (mesh) narrow-band half width of the level set, voxels (default 3; 3..20)\n"
    "  --size N voxels per axis (default 128 for shell and torus, 256 for vessel); the object keeps its\n"
    "           world size, so --size 512 halves the voxel size\n"
    "  --noise  standard deviation of the additive noise, in density units (default 20; material is 1000)\n"
    "  --blur   standard deviation of the Gaussian blur in world units (default 1 = one voxel at the\n"
    "           default size); for mesh, in voxels (default 1)\n"
    "  --seed   seed of the noise (default 1)\n"
    "examples:\n"
    "  vdb_isofit_synth vessel vessel256.vdb\n"
    "  vdb_isofit_synth vessel vessel512.vdb --size 512\n"
    "  vdb_isofit_synth torus torus.vdb && vdb_isofit torus.vdb -o torus.ply\n"
    "  vdb_isofit_synth mesh bunny_ls.vdb --mesh bunny00.off --voxel 0.005 --level-set\n";

constexpr double kMaterial = 1000.0;
constexpr double kIso = 500.0;
constexpr double kWall = 3.0; // world units: 3 voxels at the default size

double Phi(double x) { return 0.5 * std::erfc(-x / std::sqrt(2.0)); }

/// Blurred indicator of a wall of thickness kWall at unsigned distance u from its mid-surface.
double wall_density(double u, double sigma)
{
    return kMaterial * (Phi((0.5 * kWall - u) / sigma) - Phi((-0.5 * kWall - u) / sigma));
}

/// Blurred indicator of a solid at signed distance sd from its boundary (negative inside).
double solid_density(double sd, double sigma) { return kMaterial * Phi(-sd / sigma); }

/// splitmix64: a counter-based generator, so noise depends on (voxel, seed) only.
uint64_t splitmix(uint64_t x)
{
    x += 0x9E3779B97F4A7C15ull;
    x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
    x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
    return x ^ (x >> 31);
}

double gaussian_noise(const openvdb::Coord& c, uint64_t seed)
{
    const uint64_t key = (uint64_t(uint32_t(c.x())) << 42) ^ (uint64_t(uint32_t(c.y())) << 21) ^
                         uint64_t(uint32_t(c.z())) ^ (seed * 0xD1B54A32D192ED03ull);
    const uint64_t a = splitmix(key), b = splitmix(a);
    const double u1 = (double(a >> 11) + 0.5) / 9007199254740992.0;
    const double u2 = double(b >> 11) / 9007199254740992.0;
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
}

/// The vessel's mid-surface is a surface of revolution about the vertical axis through (128, 128); its
/// meridian is a polyline in the (rho, z) half-plane: the bottom disc, then a Catmull-Rom spline through
/// an amphora's profile (foot, belly, shoulder, neck, flared lip), ending open at the rim. The distance to
/// a surface of revolution is the distance to its meridian in the half-plane, tabulated once on a fine
/// grid (sampled bilinearly per voxel) up to a cut-off beyond which the density is 0.
class VesselProfile
{
public:
    static constexpr double kAxis = 128.0, kCell = 0.0625, kCut = 10.0;
    static constexpr double kRhoMax = 128.0, kZMax = 256.0;

    VesselProfile()
    {
        const std::vector<std::array<double, 2>> ctrl = {
            {30, 16}, {58, 40}, {88, 95}, {84, 140}, {52, 185}, {34, 212}, {46, 240}};
        mPoly.push_back({0.0, 16.0});
        for (size_t s = 0; s + 1 < ctrl.size(); ++s) {
            const auto& p0 = ctrl[s == 0 ? 0 : s - 1];
            const auto& p1 = ctrl[s];
            const auto& p2 = ctrl[s + 1];
            const auto& p3 = ctrl[std::min(s + 2, ctrl.size() - 1)];
            for (int k = 0; k < 64; ++k) {
                const double t = k / 64.0, t2 = t * t, t3 = t2 * t;
                std::array<double, 2> q;
                for (int d = 0; d < 2; ++d)
                    q[d] = 0.5 * (2 * p1[d] + (-p0[d] + p2[d]) * t + (2 * p0[d] - 5 * p1[d] + 4 * p2[d] - p3[d]) * t2 +
                                  (-p0[d] + 3 * p1[d] - 3 * p2[d] + p3[d]) * t3);
                mPoly.push_back(q);
            }
        }
        mPoly.push_back(ctrl.back());
        mNr = int(kRhoMax / kCell) + 2;
        mNz = int(kZMax / kCell) + 2;
        mTable.assign(size_t(mNr) * size_t(mNz), kCut);
        // Rasterise each segment's neighbourhood: O(segments * cut-off area), not O(table * segments).
        for (size_t s = 0; s + 1 < mPoly.size(); ++s) {
            const auto& a = mPoly[s];
            const auto& b = mPoly[s + 1];
            const int r0 = std::max(0, int(std::floor((std::min(a[0], b[0]) - kCut) / kCell)));
            const int r1 = std::min(mNr - 1, int(std::ceil((std::max(a[0], b[0]) + kCut) / kCell)));
            const int z0 = std::max(0, int(std::floor((std::min(a[1], b[1]) - kCut) / kCell)));
            const int z1 = std::min(mNz - 1, int(std::ceil((std::max(a[1], b[1]) + kCut) / kCell)));
            const double ex = b[0] - a[0], ez = b[1] - a[1], len2 = ex * ex + ez * ez;
            for (int iz = z0; iz <= z1; ++iz)
                for (int ir = r0; ir <= r1; ++ir) {
                    const double pr = ir * kCell, pz = iz * kCell;
                    double t = len2 > 0 ? ((pr - a[0]) * ex + (pz - a[1]) * ez) / len2 : 0.0;
                    t = std::clamp(t, 0.0, 1.0);
                    const double dr = pr - (a[0] + t * ex), dz = pz - (a[1] + t * ez);
                    double& cell = mTable[size_t(iz) * mNr + ir];
                    cell = std::min(cell, std::sqrt(dr * dr + dz * dz));
                }
        }
    }

    /// Unsigned distance (world units) from (x, y, z) to the mid-surface, capped at kCut.
    double distance(double x, double y, double z) const
    {
        const double rho = std::hypot(x - kAxis, y - kAxis);
        const double fr = rho / kCell, fz = z / kCell;
        if (fr < 0 || fz < 0 || fr >= mNr - 1 || fz >= mNz - 1) return kCut;
        const int ir = int(fr), iz = int(fz);
        const double tr = fr - ir, tz = fz - iz;
        auto at = [&](int r, int zz) { return mTable[size_t(zz) * mNr + r]; };
        return (1 - tz) * ((1 - tr) * at(ir, iz) + tr * at(ir + 1, iz)) +
               tz * ((1 - tr) * at(ir, iz + 1) + tr * at(ir + 1, iz + 1));
    }

private:
    std::vector<std::array<double, 2>> mPoly;
    std::vector<double> mTable;
    int mNr = 0, mNz = 0;
};

/// What the mesh case needs (all from the command line).
struct MeshCase
{
    std::string path;      ///< the mesh file
    double scale = 1.0;    ///< multiplies the mesh's coordinates
    double voxel = 0.0;    ///< world units (after scale)
    bool levelSet = false; ///< write the level set, not the fog
    double band = 3.0;     ///< narrow-band half width, voxels
};

/// The mesh case: meshToLevelSet at the requested voxel size (cell-centred index space: voxel centres at
/// integer index coordinates, as everywhere in OpenVDB). The fog is made from a level set of half width
/// 4 blur sigmas (plus 2 voxels) so the blurred step is resolved, then densified over the object's box
/// padded by that width; beyond the band the sign alone decides (material inside, air outside).
openvdb::GridBase::Ptr make_mesh_volume(const MeshCase& mc, double blurVoxels, double noise, uint64_t seed,
                                        double& isoOut, std::string& summary)
{
    const vdb_isofit::Mesh mesh = vdb_isofit::read_mesh(mc.path);
    if (mesh.triangles.empty()) throw std::runtime_error("mesh '" + mc.path + "' has no triangles");
    auto xform = openvdb::math::Transform::createLinearTransform(mc.voxel);
    std::vector<openvdb::Vec3s> points;
    points.reserve(mesh.points.size());
    for (const auto& p : mesh.points) points.push_back(openvdb::Vec3s(p * mc.scale));
    std::vector<openvdb::Vec3I> tris;
    tris.reserve(mesh.triangles.size());
    for (const auto& t : mesh.triangles) tris.emplace_back(t[0], t[1], t[2]);
    const double halfWidth = mc.levelSet ? mc.band : std::max(3.0, 4.0 * blurVoxels + 2.0);
    openvdb::FloatGrid::Ptr ls =
        openvdb::tools::meshToLevelSet<openvdb::FloatGrid>(*xform, points, tris, float(halfWidth));
    if (ls->tree().activeVoxelCount() == 0)
        throw std::runtime_error("mesh '" + mc.path + "' gave an empty level set at voxel " +
                                 std::to_string(mc.voxel) + "; check --voxel and --scale");
    const openvdb::CoordBBox box = ls->evalActiveVoxelBoundingBox();
    std::ostringstream os;
    os << "mesh " << mc.path << " x" << mc.scale << ", voxel " << mc.voxel << ", "
       << box.dim().x() << "x" << box.dim().y() << "x" << box.dim().z() << " voxels";
    if (mc.levelSet) {
        ls->setName("surface");
        isoOut = 0.0;
        os << ", level set half width " << halfWidth;
        summary = os.str();
        return ls;
    }
    // CT-like fog from the signed distance (world units; sigma in world units too).
    const double sigma = blurVoxels * mc.voxel;
    auto fog = openvdb::FloatGrid::create(0.0f);
    fog->setTransform(xform->copy());
    fog->tree().denseFill(box, 0.0f, true);
    openvdb::tree::LeafManager<openvdb::FloatTree> leaves(fog->tree());
    leaves.foreach([&](openvdb::FloatTree::LeafNodeType& leaf, size_t) {
        auto acc = ls->getConstAccessor(); // per leaf: accessors are not shared between threads
        for (auto it = leaf.beginValueOn(); it; ++it) {
            const openvdb::Coord c = it.getCoord();
            double v = solid_density(double(acc.getValue(c)), sigma);
            if (noise > 0) v += noise * gaussian_noise(c, seed);
            it.setValue(float(std::round(v)));
        }
    });
    fog->setName("density");
    fog->setGridClass(openvdb::GRID_FOG_VOLUME);
    isoOut = kIso;
    os << ", fog blur " << blurVoxels << " voxels, noise " << noise << " (seed " << seed << ")";
    summary = os.str();
    return fog;
}

using vdb_isofit::cli::UsageError;

} // namespace

int main(int argc, char* argv[])
{
    vdb_isofit::install_signal_cleanup();  // SIGINT/SIGTERM/SIGHUP leave no temporary output file
    std::string kase, output;
    int size = 0;
    double noise = 20.0, blur = 1.0;
    uint64_t seed = 1;
    bool quiet = false, haveBlur = false;
    MeshCase meshCase;
    try {
        vdb_isofit::cli::Args a(argc, argv);
        while (a.next()) {
            if (a.is("-h", "--help")) {
                std::cout << kUsage;
                return 0;
            } else if (a.is("--size")) {
                size = a.integer(16, 2048);
            } else if (a.is("--noise")) {
                noise = a.number();
                if (noise < 0) throw UsageError("--noise needs a value >= 0");
            } else if (a.is("--blur")) {
                blur = a.number();
                if (!(blur > 0)) throw UsageError("--blur needs a value > 0");
                haveBlur = true;
            } else if (a.is("--mesh")) {
                meshCase.path = a.value();
            } else if (a.is("--scale")) {
                meshCase.scale = a.number();
                if (!(meshCase.scale > 0)) throw UsageError("--scale needs a value > 0");
            } else if (a.is("--voxel")) {
                meshCase.voxel = a.number();
                if (!(meshCase.voxel > 0)) throw UsageError("--voxel needs a value > 0");
            } else if (a.is("--level-set")) {
                meshCase.levelSet = true;
            } else if (a.is("--band")) {
                meshCase.band = a.number();
                if (!(meshCase.band >= 3 && meshCase.band <= 20)) throw UsageError("--band needs a value in [3, 20]");
            } else if (a.is("--seed")) {
                seed = uint64_t(a.integer(0, 2147483647));
            } else if (a.is("--quiet", "-q")) {
                quiet = true;
            } else {
                a.positional({&kase, &output});
            }
        }
        if (kase.empty() || output.empty()) throw UsageError("need CASE and OUTPUT.vdb");
        if (kase != "shell" && kase != "torus" && kase != "vessel" && kase != "mesh")
            throw UsageError("unknown case '" + kase + "' (use shell, torus, vessel or mesh)");
        if (kase == "mesh" && (meshCase.path.empty() || !(meshCase.voxel > 0)))
            throw UsageError("the mesh case needs --mesh FILE and --voxel H");
        if (kase != "mesh" && (!meshCase.path.empty() || meshCase.voxel > 0 || meshCase.levelSet))
            throw UsageError("--mesh, --voxel and --level-set are for the mesh case only");
    } catch (const UsageError& e) {
        std::cerr << "vdb_isofit_synth: " << e.what() << "\n" << kUsage;
        return 2;
    }

    try {
        openvdb::initialize();
        openvdb::GridBase::Ptr out_grid;
        std::string summary;
        if (kase == "mesh") {
            double iso = 0.0;
            out_grid = make_mesh_volume(meshCase, haveBlur ? blur : 1.0, noise, seed, iso, summary);
            out_grid->insertMeta("iso_value", openvdb::FloatMetadata(float(iso)));
            out_grid->insertMeta("synth_case", openvdb::StringMetadata(meshCase.levelSet ? "mesh_level_set" : "mesh_fog"));
            out_grid->insertMeta("synth_mesh", openvdb::StringMetadata(
                std::filesystem::path(meshCase.path).filename().string()));
            out_grid->insertMeta("synth_mesh_scale", openvdb::FloatMetadata(float(meshCase.scale)));
            if (!meshCase.levelSet) {
                out_grid->insertMeta("synth_material", openvdb::FloatMetadata(float(kMaterial)));
                out_grid->insertMeta("synth_blur_voxels", openvdb::FloatMetadata(float(haveBlur ? blur : 1.0)));
                out_grid->insertMeta("synth_noise_sigma", openvdb::FloatMetadata(float(noise)));
                out_grid->insertMeta("synth_seed", openvdb::Int64Metadata(int64_t(seed)));
            }
        } else {
        const double extent = kase == "vessel" ? 256.0 : 128.0; // world units of the box
        if (size == 0) size = int(extent);
        const double h = extent / size;
        // Voxel centres at h*(i + 1/2): the box [0, extent]^3 is covered the same way at every size.
        auto grid = openvdb::FloatGrid::create(0.0f);
        grid->setTransform(openvdb::math::Transform::createLinearTransform(h));
        grid->transform().postTranslate(openvdb::Vec3d(0.5 * h));
        grid->tree().denseFill(openvdb::CoordBBox(openvdb::Coord(0), openvdb::Coord(size - 1)), 0.0f, true);

        std::unique_ptr<VesselProfile> vessel;
        if (kase == "vessel") vessel = std::make_unique<VesselProfile>();
        // Torus frame: rotate world into the torus's own frame (30 deg about x, then 20 deg about y).
        const double ax = 30.0 * M_PI / 180.0, ay = 20.0 * M_PI / 180.0;
        const openvdb::Mat3d rot = openvdb::math::rotation<openvdb::Mat3d>(openvdb::math::X_AXIS, ax) *
                                   openvdb::math::rotation<openvdb::Mat3d>(openvdb::math::Y_AXIS, ay);
        const openvdb::Vec3d centre(0.5 * extent);

        openvdb::tree::LeafManager<openvdb::FloatTree> leaves(grid->tree());
        const auto& xform = grid->transform();
        leaves.foreach([&](openvdb::FloatTree::LeafNodeType& leaf, size_t) {
            for (auto it = leaf.beginValueOn(); it; ++it) {
                const openvdb::Coord c = it.getCoord();
                const openvdb::Vec3d p = xform.indexToWorld(c);
                double v = 0.0;
                if (vessel) {
                    v = wall_density(vessel->distance(p.x(), p.y(), p.z()), blur);
                } else if (kase == "shell") {
                    v = wall_density(std::abs((p - centre).length() - 40.0), blur);
                } else {
                    const openvdb::Vec3d q = rot.transform(p - centre);
                    const double sd = std::hypot(std::hypot(q.x(), q.y()) - 30.0, q.z()) - 10.0;
                    v = solid_density(sd, blur);
                }
                if (noise > 0) v += noise * gaussian_noise(c, seed);
                // Integer values, as a CT scanner stores them (int16 HU): also lets the file compress.
                it.setValue(float(std::round(v)));
            }
        });

        grid->setName("density");
        grid->setGridClass(openvdb::GRID_FOG_VOLUME);
        grid->insertMeta("iso_value", openvdb::FloatMetadata(float(kIso)));
        grid->insertMeta("synth_case", openvdb::StringMetadata(kase));
        grid->insertMeta("synth_material", openvdb::FloatMetadata(float(kMaterial)));
        grid->insertMeta("synth_blur_world", openvdb::FloatMetadata(float(blur)));
        grid->insertMeta("synth_noise_sigma", openvdb::FloatMetadata(float(noise)));
        grid->insertMeta("synth_seed", openvdb::Int64Metadata(int64_t(seed)));
        grid->insertMeta("synth_wall_world", openvdb::FloatMetadata(float(kWall)));
        std::ostringstream os;
        os << kase << " " << size << "^3, voxel " << h << ", blur " << blur << ", noise " << noise << " (seed "
           << seed << "), iso " << kIso;
        summary = os.str();
        out_grid = grid;
        }

        vdb_isofit::write_vdb(output, openvdb::GridCPtrVec{out_grid});  // temporary + checked writes + rename
        if (!quiet)
            std::cerr << "vdb_isofit_synth: " << summary << " -> " << output << "\n";
        return 0;
    } catch (const std::exception& e) {
        std::cerr << "vdb_isofit_synth: " << e.what() << "\n";
        return 1;
    }
}
