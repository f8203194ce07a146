/// @file stats.cpp
/// Hand-written JSON (no dependency for one flat object); written via temp file + rename like every output.

#include "vdb_isofit/stats.h"

#include "vdb_isofit/output_file.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/printable.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <system_error>
#include <unistd.h>

namespace vdb_isofit {

namespace {

std::string quote(const std::string& raw)
{
    // Grid names and warnings come from the input file: printable() first keeps the JSON valid UTF-8.
    const std::string s = printable(raw);
    std::string out = "\"";
    for (const char c : s) {
        switch (c) {
        case '"': out += "\\\""; break;
        case '\\': out += "\\\\"; break;
        case '\n': out += "\\n"; break;
        case '\t': out += "\\t"; break;
        default:
            if (static_cast<unsigned char>(c) < 0x20) {
                char buf[8];
                std::snprintf(buf, sizeof buf, "\\u%04x", c);
                out += buf;
            } else {
                out += c;
            }
        }
    }
    return out + "\"";
}

std::string num(double v)
{
    if (!std::isfinite(v)) return "null";
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.9g", v);
    return buf;
}

/// Small writer of one JSON object with nesting; keeps commas right.
class Json
{
public:
    void open(const std::string& key = "") { item(key); s << "{"; first = true; ++depth; }
    void close() { --depth; s << "\n" << pad() << "}"; first = false; }
    void openArray(const std::string& key) { item(key); s << "["; first = true; ++depth; }
    void closeArray() { --depth; s << "\n" << pad() << "]"; first = false; }
    void kv(const std::string& key, const std::string& raw) { item(key); s << raw; }
    void str(const std::string& key, const std::string& v) { kv(key, quote(v)); }
    void n(const std::string& key, double v) { kv(key, num(v)); }
    void u(const std::string& key, size_t v) { kv(key, std::to_string(v)); }
    void i(const std::string& key, long v) { kv(key, std::to_string(v)); }
    void b(const std::string& key, bool v) { kv(key, v ? "true" : "false"); }
    std::string text() const { return s.str() + "\n"; }

private:
    void item(const std::string& key)
    {
        if (depth > 0) s << (first ? "\n" : ",\n") << pad();
        first = false;
        if (!key.empty()) s << quote(key) << ": ";
    }
    std::string pad() const { return std::string(2 * depth, ' '); }
    std::ostringstream s;
    bool first = true;
    int depth = 0;
};

} // namespace

std::string stats_json(const FitStats& st)
{
    Json j;
    j.open();
    j.str("tool", "vdb_isofit");
    j.str("version", VDB_ISOFIT_VERSION);
    j.open("input");
    j.str("path", st.input);
    j.str("grid", st.grid);
    j.str("kind", st.kind);
    j.n("iso", st.iso);
    j.str("iso_source", st.isoSource);
    j.str("world_frame", st.worldFrame);
    j.close();
    j.i("levels", st.levels);
    j.str("level_reason", st.levelReason);
    j.str("path", st.path);
    j.str("path_reason", st.pathReason);
    if (st.paperMaxErrorVoxels >= 0) j.n("paper_path_max_error_voxels", st.paperMaxErrorVoxels);
    if (st.topologyMaxErrorVoxels >= 0) j.n("topology_path_max_error_voxels", st.topologyMaxErrorVoxels);
    j.openArray("voxel_size");
    for (double v : st.voxelSize) j.kv("", num(v));
    j.closeArray();
    j.openArray("active_voxels");
    for (size_t v : st.activeVoxels) j.kv("", std::to_string(v));
    j.closeArray();
    j.open("base_mesh");
    j.u("triangles_marching_cubes", st.baseTrianglesRaw);
    j.u("triangles_decimated", st.baseTrianglesDecimated);
    j.n("decimation_reduction", st.decimationReduction);
    j.u("triangles", st.baseTriangles);
    j.u("vertices", st.baseVertices);
    j.close();
    j.open("epsilon");
    j.n("world", st.epsilonWorld);
    j.n("voxels", st.epsilonVoxels);
    j.close();
    j.openArray("fit");
    for (const LevelStats& ls : st.perLevel) {
        j.open();
        j.i("level", ls.level);
        j.n("voxel_size", ls.voxelSize);
        j.u("triangles_in", ls.trianglesIn);
        j.u("triangles_out", ls.trianglesOut);
        j.u("vertices_out", ls.verticesOut);
        j.i("rounds", ls.rounds);
        j.b("uniform_step", ls.uniform);
        j.u("refine_marked", ls.refineMarked);
        j.u("refine_blocked_min_edge", ls.refineBlocked);
        j.u("projection_failures", ls.projectionFailures);
        j.n("mean_move", ls.meanMove);
        j.n("max_move", ls.maxMove);
        j.n("seconds", ls.seconds);
        j.close();
    }
    j.closeArray();
    j.i("adaptive_rounds", st.adaptiveRoundsDone);
    j.str("stop_reason", st.stopReason);
    j.u("projection_failures", st.projectionFailures);
    j.u("off_surface_vertices", st.offSurfaceVertices);
    j.b("topology_stalled", st.topologyStalled);
    j.u("triangle_budget", st.triangleBudget);
    j.u("specks_dropped", st.specksDropped);
    j.u("folded_edges_before_repair", st.foldedEdgesBeforeRepair);
    j.u("folded_edges_after_repair", st.foldedEdgesAfterRepair);
    j.u("fold_flips", st.foldFlips);
    j.u("uncover_undone", st.uncoverUndone);
    j.open("output");
    j.u("vertices", st.vertices);
    j.u("triangles", st.triangles);
    j.i("max_refinement_level", st.maxRefinementLevel);
    j.u("green_triangles", st.greenTriangles);
    j.i("components", st.components);
    j.i("genus", st.genus);
    j.n("valence6_fraction", st.valence6);
    j.n("min_angle_degrees", st.minAngleMin);
    j.n("mean_min_angle_degrees", st.minAngleMean);
    j.close();
    j.open("error");
    j.str("measure", "|d^0| at 7 face samples per triangle (edge midpoints, centroid, (4,1,1)/6 points)");
    j.u("samples", st.error.samples);
    j.n("mean_world", st.error.meanWorld);
    j.n("max_world", st.error.maxWorld);
    j.n("mean_voxels", st.error.meanVoxels);
    j.n("max_voxels", st.error.maxVoxels);
    j.u("triangles_above_epsilon", st.error.trianglesAboveEpsilon);
    j.n("vertex_max_voxels", st.error.vertexMaxVoxels);
    j.n("area_share_above_bound", st.error.areaShareAboveBound);
    j.open("coverage");
    j.str("measure", "sign changes of phi^0 on voxel edges (marching-cubes vertices) farther than the bound from the output");
    j.u("crossings", st.error.coverage.crossings);
    j.u("misses", st.error.coverage.misses);
    j.n("max_miss_voxels", st.error.coverage.maxMissVoxels);
    j.n("seconds", st.error.coverage.seconds);
    j.close();
    j.close();
    j.open("seconds");
    j.n("read", st.secondsRead);
    j.n("prepare", st.secondsPrepare);
    j.n("pyramid", st.secondsPyramid);
    j.n("distance", st.secondsDistance);
    j.n("base_mesh", st.secondsBaseMesh);
    j.n("decimate", st.secondsDecimate);
    j.n("improve", st.secondsImprove);
    j.n("fit", st.secondsFit);
    j.n("final_projection", st.secondsFinal);
    j.n("total", st.secondsTotal);
    j.close();
    j.openArray("warnings");
    for (const std::string& w : st.warnings) j.kv("", quote(w));
    j.closeArray();
    j.close();
    return j.text();
}

void write_stats_json(const std::string& path, const FitStats& stats)
{
    write_file_atomically(path, stats_json(stats));  // output_file.h: temporary + checked writes + rename
}

} // namespace vdb_isofit
