// vdb_isofit: OpenVDB volume -> semi-regular triangle mesh of an iso-surface (Wood/Kobbelt-style
// hierarchical fitting, see README). A thin CLI: one options struct, argument parsing, progress on stderr,
// and one try/catch that turns an exception into one stderr line and an exit status
// (0 ok, 2 usage error, 1 any other error). No algorithm lives here.
#include "cli_args.h"
#include "huge_pages.h"
#include "vdb_isofit/distance.h"
#include "vdb_isofit/errors.h"
#include "vdb_isofit/printable.h"
#include "vdb_isofit/fit.h"
#include "vdb_isofit/mesh_io.h"
#include "vdb_isofit/output_file.h"
#include "vdb_isofit/pyramid.h"
#include "vdb_isofit/stats.h"
#include "vdb_isofit/vdb_io.h"
#include "vdb_isofit/volume.h"

#include <openvdb/openvdb.h>
#include <tbb/global_control.h>
#include <tbb/tick_count.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#ifdef __GLIBC__
#include <malloc.h>  // mallopt (see main)
#include <unistd.h>  // execv (see huge_pages_for_the_heap)
#endif
#include <cstring>
#include <fstream>
#include <iostream>
#include <memory>
#include <optional>
#include <sstream>
#include <string>

namespace {

const char* kUsage =
    "usage: vdb_isofit INPUT [-o OUT.{ply,obj,off}] [options]\n"
    "\n"
    "Extract the iso-surface of a volume as a semi-regular triangle mesh (hierarchical fitting on a\n"
    "max-dilation pyramid of the volume).\n"
    "INPUT: an OpenVDB .vdb, a scan (NIfTI .nii/.nii.gz/.hdr, NRRD .nrrd/.nhdr, MetaImage .mha/.mhd,\n"
    "MINC .mnc, DICOM file, INR .inr) or a folder holding a DICOM series. Scans are placed in RAS (mm).\n"
    "\n"
    "options:\n"
    "  -o, --output FILE        mesh to write: .ply (binary), .obj or .off\n"
    "  --grid NAME              grid to read (default: the first float or double grid)\n"
    "  --iso V|auto             iso-value in the grid's units (default: the grid's iso_value metadata,\n"
    "                           else 0 for level sets and the midpoint of the value range for fog volumes);\n"
    "                           auto: the Otsu threshold of the histogram (printed and in --stats)\n"
    "  --series UID             DICOM folder with several series: the one to read (the error lists them)\n"
    "  --levels N               pyramid levels incl. the input (default 0 = automatic, with a topology guard)\n"
    "  --epsilon E              refinement tolerance in world units\n"
    "  --epsilon-voxels E       refinement tolerance in voxels of the input (default 0.2)\n"
    "  --alpha A                short-edge threshold of the base-mesh decimation, x voxel size (default 0.5)\n"
    "  --threads N              worker threads (default: all cores)\n"
    "  --stats FILE.json        write statistics (levels, counts, seconds per stage, error)\n"
    "  --write-pyramid FILE.vdb write every pyramid level and distance field (level 0: density and\n"
    "                           surface, as Blender and Houdini expect; then density_l<l>, distance_l<l>)\n"
    "  --base-mesh FILE         write the decimated base mesh (.ply, .obj or .off)\n"
    "  --path paper|auto|topology  coarse-to-fine route (default auto: the paper's pyramid, kept when its\n"
    "                           max error is <= 1 voxel, every vertex projected and (from 150k MC triangles\n"
    "                           up) at most a quarter of MC's triangles, else also a base map of the\n"
    "                           full-resolution surface, which keeps its topology, and the output closer to\n"
    "                           S^0 or, both within 1 voxel, within that budget; on level 0 alone the base\n"
    "                           map first; paper: always the pyramid; topology: always the base map)\n"
    "  --no-budget              (auto) choose by closeness to S^0 alone, whatever the triangle count\n"
    "  --coarsen-base           (with --path paper) when the topology guard keeps level 0 alone (scans whose handles dilation\n"
    "                           closes), coarsen its full-resolution base mesh (topology-preserving,\n"
    "                           error-bounded collapses): ~1/3 of the triangles, lower error, worse shape\n"
    "  --anisotropy auto|index|resample  non-cubic voxels: index fits on the input's own samples in\n"
    "                           index space and maps the mesh through the grid's transform; resample\n"
    "                           resamples them to cubic voxels of the smallest spacing (trilinear); auto\n"
    "                           (default) resamples where the transform stretches more than 2:1 (CT slices\n"
    "                           3x their pixel size), whose triangles index space would stretch as much\n"
    "  --resample-anisotropic   the same as --anisotropy resample\n"
    "  --quiet                  no progress on stderr\n"
    "  --help                   this text\n"
    "  --version                print the version\n"
    "\n"
    "examples:\n"
    "  vdb_isofit scan.vdb -o scan.ply --iso 500\n"
    "  vdb_isofit ct_series/ -o ct.ply --iso auto\n"
    "  vdb_isofit bunny_ls.vdb -o bunny.obj --epsilon-voxels 0.1 --stats bunny.json\n"
    "  vdb_isofit ct.vdb --grid density --iso 1200 --levels 4 --write-pyramid ct_levels.vdb\n"
    "\n"
    "exit status: 0 success, 2 usage error, 1 any other error (one line on stderr; no output file).\n";

using vdb_isofit::cli::UsageError;

/// Every option of the CLI (issue 3), parsed once.
struct CliOptions
{
    std::string input;
    std::string output;                 ///< -o; empty = no mesh
    std::string grid;                   ///< --grid
    std::optional<double> iso;          ///< --iso, input units
    bool isoAuto = false;               ///< --iso auto
    std::string series;                 ///< --series UID
    int levels = 0;                     ///< --levels, 0 = automatic
    std::optional<double> epsilon;      ///< --epsilon, world units
    std::optional<double> epsilonVoxels; ///< --epsilon-voxels, voxels of level 0
    double alpha = 0.5;                 ///< --alpha, x voxel size of the coarsest level
    int threads = 0;                    ///< --threads, 0 = all
    std::string stats;                  ///< --stats FILE.json
    std::string writePyramid;           ///< --write-pyramid FILE.vdb
    std::string baseMesh;               ///< --base-mesh FILE
    std::string anisotropy = "auto";    ///< --anisotropy (--resample-anisotropic: "resample")
    bool coarsenBase = false;           ///< --coarsen-base
    std::string path;                   ///< --path, empty = auto
    bool noBudget = false;              ///< --no-budget
    bool quiet = false;
    bool help = false;
    bool version = false;
};

bool has_mesh_extension(const std::string& path)
{
    const auto dot = path.rfind('.');
    if (dot == std::string::npos) return false;
    std::string ext = path.substr(dot + 1);
    for (auto& c : ext) c = char(std::tolower(static_cast<unsigned char>(c)));
    return ext == "ply" || ext == "obj" || ext == "off";
}

CliOptions parse_args(int argc, char* argv[])
{
    CliOptions o;
    vdb_isofit::cli::Args a(argc, argv);
    while (a.next()) {
        if (a.is("--help", "-h")) o.help = true;
        else if (a.is("--version")) o.version = true;
        else if (a.is("-o", "--output")) o.output = a.value();
        else if (a.is("--grid")) o.grid = a.value();
        else if (a.is("--iso")) {
            const std::string v = a.value();
            if (v == "auto") o.isoAuto = true;
            else o.iso = vdb_isofit::cli::parse_number("--iso", v);
        }
        else if (a.is("--series")) o.series = a.value();
        else if (a.is("--levels")) o.levels = a.integer(0, 16);
        else if (a.is("--epsilon")) o.epsilon = a.number();
        else if (a.is("--epsilon-voxels")) o.epsilonVoxels = a.number();
        else if (a.is("--alpha")) o.alpha = a.number();
        else if (a.is("--threads")) o.threads = a.integer(1, 1024);
        else if (a.is("--stats")) o.stats = a.value();
        else if (a.is("--write-pyramid")) o.writePyramid = a.value();
        else if (a.is("--base-mesh")) o.baseMesh = a.value();
        else if (a.is("--resample-anisotropic")) o.anisotropy = "resample";
        else if (a.is("--anisotropy")) {
            o.anisotropy = a.value();
            if (o.anisotropy != "auto" && o.anisotropy != "index" && o.anisotropy != "resample")
                throw UsageError("--anisotropy must be auto, index or resample, got '" + o.anisotropy + "'");
        }
        else if (a.is("--coarsen-base")) o.coarsenBase = true;
        else if (a.is("--no-budget")) o.noBudget = true;
        else if (a.is("--path")) {
            o.path = a.value();
            if (o.path != "auto" && o.path != "paper" && o.path != "topology")
                throw UsageError("--path must be auto, paper or topology, got '" + o.path + "'");
        }
        else if (a.is("--quiet", "-q")) o.quiet = true;
        else a.positional({&o.input});
    }
    if (o.help || o.version) return o;
    if (o.input.empty()) throw UsageError("no input given: pass INPUT (a .vdb, a scan file or a DICOM folder)");
    if (o.epsilon && o.epsilonVoxels) throw UsageError("give --epsilon or --epsilon-voxels, not both");
    if (o.epsilon && !(*o.epsilon > 0)) throw UsageError("--epsilon needs a value > 0");
    if (o.epsilonVoxels && !(*o.epsilonVoxels > 0)) throw UsageError("--epsilon-voxels needs a value > 0");
    if (!(o.alpha > 0 && o.alpha <= 2)) throw UsageError("--alpha needs a value in (0, 2]");
    if (!o.output.empty() && !has_mesh_extension(o.output))
        throw UsageError("-o needs a .ply, .obj or .off file name, not '" + o.output + "'");
    if (!o.baseMesh.empty() && !has_mesh_extension(o.baseMesh))
        throw UsageError("--base-mesh needs a .ply, .obj or .off file name, not '" + o.baseMesh + "'");
    if (!o.baseMesh.empty() && o.output.empty()) throw UsageError("--base-mesh needs -o (the fitting run)");
    return o;
}

/// Progress lines on stderr (unless --quiet).
struct Progress
{
    bool quiet = false;
    void operator()(const std::string& line) const
    {
        // Lines quote grid names and warnings from the input file: escaped like every error message.
        if (!quiet) std::cerr << "vdb_isofit: " << vdb_isofit::printable(line) << "\n";
    }
};

std::string fixed(double v, int digits = 3)
{
    std::ostringstream os;
    os.setf(std::ios::fixed);
    os.precision(digits);
    os << v;
    return os.str();
}

/// A world-unit quantity (voxel size, iso-value) at 6 significant digits: micro-CT voxels of 2e-5 and
/// CT values of 3e4 both stay readable, where fixed digits print 0.0000 or long tails.
std::string general(double v)
{
    std::ostringstream os;
    os.precision(6);
    os << v;
    return os.str();
}

/// The frame the mesh's coordinates are in, for its header (README "World frame").
std::string world_frame_comment(const vdb_isofit::Volume& vol)
{
    if (vol.worldFrame == "RAS")
        return "world frame: RAS (+x patient right, +y anterior, +z superior), mm; iso " + general(vol.iso);
    if (!vol.worldFrame.empty()) return "world frame: " + vol.worldFrame + "; iso " + general(vol.iso);
    return "world frame: the input grid's world (its transform), iso " + general(vol.iso);
}

int run(const CliOptions& o)
{
    using namespace vdb_isofit;
    const tbb::tick_count t0 = tbb::tick_count::now();
    const Progress progress{o.quiet};
    std::unique_ptr<tbb::global_control> threads;
    if (o.threads > 0)
        threads = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism, size_t(o.threads));

    // Fail before any long computation when an output cannot be written.
    for (const std::string* out : {&o.output, &o.stats, &o.writePyramid, &o.baseMesh})
        if (!out->empty()) check_writable(*out);
    // 1. Input.
    VolumeOptions vo;
    vo.gridName = o.grid;
    vo.iso = o.iso;
    vo.isoAuto = o.isoAuto;
    vo.series = o.series;
    vo.anisotropy = o.anisotropy == "resample" ? Anisotropy::Resample
                    : o.anisotropy == "index"  ? Anisotropy::IndexSpace
                                               : Anisotropy::Auto;
    const Volume vol = read_volume(o.input, vo);
    for (const auto& w : vol.warnings) progress("warning: " + w);
    const openvdb::CoordBBox bb = vol.phi->evalActiveVoxelBoundingBox();
    progress("read " + o.input + ": grid '" + vol.gridName + "' [" + vol.inputValueType + "], " +
             (vol.kind == VolumeKind::LevelSet ? "level set" : "fog") + ", iso " + general(vol.iso) +
             ", voxel " + general(vol.voxelSize) + ", " + std::to_string(bb.dim().x()) + "x" +
             std::to_string(bb.dim().y()) + "x" + std::to_string(bb.dim().z()) + ", " +
             std::to_string(vol.activeVoxels) + " active voxels; read " + fixed(vol.secondsRead) + " s, prepare " +
             fixed(vol.secondsPrepare) + " s");

    // 2. Pyramid.
    PyramidOptions po;
    po.levels = o.levels;
    const Pyramid pyr = build_pyramid(vol.phi, po);
    progress("pyramid: " + std::to_string(pyr.stats.levels) + " level(s) (" + pyr.stats.reason + "), " +
             fixed(pyr.stats.seconds) + " s (topology guard " + fixed(pyr.stats.secondsGuard) + " s)");
    for (int l = 0; l < pyr.stats.levels; ++l)
        progress("  level " + std::to_string(l) + " of " + std::to_string(pyr.stats.levels - 1) + ": voxel " +
                 general(pyr.stats.voxelSize[l]) + ", " + std::to_string(pyr.stats.activeVoxels[l]) +
                 " active voxels");

    // 3. Distance fields.
    DistanceOptions dopt;
    DistanceStats ds;
    const std::vector<LevelField> fields = build_distance_fields(pyr.levels, dopt, &ds);
    progress("distance fields: method " + ds.method + ", band " + fixed(dopt.bandVoxels, 1) + " voxels, " +
             fixed(ds.secondsTotal) + " s");

    // 4. Outputs of the volume stages.
    if (!o.writePyramid.empty()) {
        const WritePyramidStats ws = write_pyramid(o.writePyramid, vol, pyr.levels, fields);
        progress("wrote " + o.writePyramid + ": " + std::to_string(ws.grids) + " grids, " +
                 std::to_string(ws.bytes) + " bytes, " + fixed(ws.seconds) + " s (levels " + fixed(ws.secondsLevels) +
                 " s, distance grids " + fixed(ws.secondsDistance) + " s, writing " + fixed(ws.secondsWrite) + " s)");
    }
    // 5. The fitting pipeline (fit.h) on these levels, and its outputs.
    if (!o.output.empty()) {
        ExtractOptions eo;
        eo.alpha = o.alpha;
        if (o.epsilon) eo.fit.epsilon = *o.epsilon;
        if (o.epsilonVoxels) eo.fit.epsilonVoxels = *o.epsilonVoxels;
        eo.fit.progress = progress;
        eo.coarsenGuardedBase = o.coarsenBase;
        eo.autoTriangleBudget = !o.noBudget;
        eo.path = o.path == "topology" ? FitPath::Topology
                  : o.path == "paper"  ? FitPath::Paper
                                       : FitPath::Auto;
        FitResult res = extract(vol, pyr, fields, eo);
        res.stats.input = o.input;
        res.stats.secondsDistance = ds.secondsTotal;
        WriteMeshOptions wo;
        wo.normals = true;
        wo.comments.push_back(world_frame_comment(vol));
        write_mesh(o.output, res.mesh, wo);
        progress("wrote " + o.output);
        if (!o.baseMesh.empty()) {
            WriteMeshOptions bo;
            bo.comments = wo.comments;
            write_mesh(o.baseMesh, res.baseMesh, bo);
            progress("wrote " + o.baseMesh + " (base mesh, " + std::to_string(res.baseMesh.triangleCount()) +
                     " triangles)");
        }
        const double total = (tbb::tick_count::now() - t0).seconds();
        res.stats.secondsTotal = total;
        if (!o.stats.empty()) {
            write_stats_json(o.stats, res.stats);
            progress("wrote " + o.stats);
        }
        const FitStats& st = res.stats;
        // One summary line (like every progress line, silent with --quiet).
        progress("done: " + std::to_string(st.levels) + " levels, base " + std::to_string(st.baseTriangles) +
                 " -> " + std::to_string(st.vertices) + " vertices, " + std::to_string(st.triangles) +
                 " triangles, error mean " + fixed(st.error.meanVoxels, 4) + " max " + fixed(st.error.maxVoxels, 4) +
                 " voxels (epsilon " + fixed(st.epsilonVoxels, 3) + "), " + std::to_string(st.projectionFailures) +
                 " failed projections, " + fixed(total) + " s in all");
        return 0;
    }

    const double total = (tbb::tick_count::now() - t0).seconds();
    if (!o.stats.empty()) {
        FitStats st;
        st.input = o.input;
        st.grid = vol.gridName;
        st.kind = vol.kind == VolumeKind::LevelSet ? "level set" : "fog";
        st.iso = vol.iso;
        st.isoSource = vol.isoSource;
        st.worldFrame = vol.worldFrame;
        st.levels = pyr.stats.levels;
        st.levelReason = pyr.stats.reason;
        st.voxelSize = pyr.stats.voxelSize;
        st.activeVoxels = pyr.stats.activeVoxels;
        st.secondsRead = vol.secondsRead;
        st.secondsPrepare = vol.secondsPrepare;
        st.secondsPyramid = pyr.stats.seconds;
        st.secondsDistance = ds.secondsTotal;
        st.secondsTotal = total;
        st.warnings = vol.warnings;
        st.warnings.push_back("no mesh: run without -o (volume stages only)");
        write_stats_json(o.stats, st);
        progress("wrote " + o.stats);
    }
    progress("done: " + std::to_string(pyr.stats.levels) + " levels, " + std::to_string(vol.activeVoxels) +
             " voxels at level 0, " + fixed(total) + " s in all; no mesh written (no -o given)");
    return 0;
}

#ifdef __GLIBC__
/// Huge pages for the heap (huge_pages.h) when this CLI is run directly rather than through the launcher:
/// re-execute once with the tunable. If the exec fails (no /proc), the run goes on as before.
void huge_pages_for_the_heap(char* argv[])
{
    const vdb_isofit_cli::HugePagesEnv env = vdb_isofit_cli::request_huge_pages();
    if (!env.changed) return;
    execv("/proc/self/exe", argv);
    vdb_isofit_cli::undo_huge_pages(env);
}
#endif

} // namespace

int main(int argc, char* argv[])
{
#ifdef __GLIBC__
    huge_pages_for_the_heap(argv);
#endif
    vdb_isofit::install_signal_cleanup();  // SIGINT/SIGTERM/SIGHUP leave no temporary output file
#ifdef __GLIBC__
    // The stages allocate and free many mesh-sized vectors (normals, next positions, per-vertex results):
    // above glibc's default 128 KiB mmap threshold each one is a fresh mmap, page-faulted and zeroed by the
    // kernel, then unmapped. Keeping them in the heap instead cut the whole process by ~8% on the 256^3 CT
    // vessel (2.46 -> 2.26 s, same peak RSS, byte-identical output). Process-wide, so the CLI sets it,
    // not the library.
    mallopt(M_MMAP_THRESHOLD, 1 << 30);
    mallopt(M_TRIM_THRESHOLD, 1 << 30);
    mallopt(M_TOP_PAD, 64 << 20);
#endif
    CliOptions o;
    try {
        o = parse_args(argc, argv);
    } catch (const UsageError& e) {
        std::cerr << "vdb_isofit: " << e.what() << " (see vdb_isofit --help)\n";
        return 2;
    }
    if (o.help) {
        std::cout << kUsage;
        return 0;
    }
    if (o.version) {
        std::cout << "vdb_isofit " << VDB_ISOFIT_VERSION << " (OpenVDB " << openvdb::getLibraryVersionString()
                  << ")\n";
        return 0;
    }
    try {
        openvdb::initialize();
        return run(o);
    } catch (const vdb_isofit::OptionError& e) {
        std::cerr << "vdb_isofit: " << vdb_isofit::printable(e.what()) << " (see vdb_isofit --help)\n";
        return 2;
    } catch (const vdb_isofit::Error& e) {
        // Messages quote grid names, header fields and OpenVDB's text about the file: escaped.
        std::cerr << "vdb_isofit: error: " << vdb_isofit::printable(e.what()) << "\n";
        return 1;
    } catch (const std::exception& e) {
        std::cerr << "vdb_isofit: internal error: " << vdb_isofit::printable(e.what()) << "\n";
        return 1;
    }
}
