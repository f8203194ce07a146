// vdb_isofit_soak: run seeds FIRST .. FIRST+COUNT-1 of the random-volume soak (soak.h) and report.
//   vdb_isofit_soak [--first N] [--count M] [--all] [--verbose] [--dump DIR]
// One line per failed seed (seed, the case, the path kept, the failed check), --all also prints the passing
// ones; then a summary: cases, passed, failures by check, levels histogram, max error seen, wall time.
// --verbose prints extract()'s progress lines (both paths' stages, Auto's reason) before each seed's line;
// --dump DIR writes each failed seed's volume (DIR/seed_N.vdb) and output mesh (DIR/seed_N.ply).
// Exit 0 when every case passed, 1 otherwise, 2 on usage errors. scripts/soak.sh runs 1000 seeds.
#include "soak.h"

#include "vdb_isofit/mesh_io.h"

#include <openvdb/openvdb.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <map>
#include <string>

using namespace vdb_isofit;
using namespace vdb_isofit::test;

int main(int argc, char** argv)
{
    uint64_t first = 1, count = 1000;
    bool all = false, verbose = false;
    std::string dump;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        if ((a == "--first" || a == "--count") && i + 1 < argc) {
            char* end = nullptr;
            const unsigned long long v = std::strtoull(argv[++i], &end, 10);
            if (!end || *end) {
                std::fprintf(stderr, "vdb_isofit_soak: %s needs a number\n", a.c_str());
                return 2;
            }
            (a == "--first" ? first : count) = v;
        } else if (a == "--all") {
            all = true;
        } else if (a == "--verbose") {
            verbose = true;
        } else if (a == "--dump" && i + 1 < argc) {
            dump = argv[++i];
        } else {
            std::fprintf(stderr, "usage: vdb_isofit_soak [--first N] [--count M] [--all] [--verbose] [--dump DIR]\n");
            return 2;
        }
    }
    openvdb::initialize();
    const auto t0 = std::chrono::steady_clock::now();
    size_t passed = 0;
    std::map<std::string, size_t> byCheck;
    std::map<int, size_t> levels;
    double maxError = 0.0;
    uint64_t worstSeed = 0;
    for (uint64_t seed = first; seed < first + count; ++seed) {
        const SoakCase c = make_soak_case(seed);
        std::function<void(const std::string&)> progress;
        if (verbose) progress = [](const std::string& line) { std::printf("  | %s\n", line.c_str()); };
        Mesh mesh;
        const SoakResult r = run_soak_case(c, progress, dump.empty() ? nullptr : &mesh);
        if (!r.ok && !dump.empty()) {
            const std::string stem = dump + "/seed_" + std::to_string(seed);
            openvdb::io::File(stem + ".vdb").write({c.grid});
            if (mesh.triangleCount()) write_mesh(stem + ".ply", mesh);
        }
        ++levels[r.levels];
        if (r.maxErrorVoxels > maxError) {
            maxError = r.maxErrorVoxels;
            worstSeed = seed;
        }
        if (r.ok) ++passed;
        else ++byCheck[r.failure.substr(0, r.failure.find(':'))];
        if (!r.ok || all)
            std::printf("seed %llu %s: %s | levels %d, %zu triangles (MC %zu), MC %d comp genus %d specks %d, "
                        "out %d comp genus %d, max error %.3f vx, path %s, folds %zu -> %zu%s%s\n",
                        (unsigned long long)seed, r.ok ? "ok" : "FAIL", c.description.c_str(), r.levels,
                        r.triangles, r.mcTriangles, r.mc.components, r.mc.genus, r.mc.specks, r.out.components,
                        r.out.genus, r.maxErrorVoxels, r.path.c_str(), r.foldedBeforeRepair, r.foldedAfterRepair, r.ok ? "" : " | ", r.failure.c_str());
        std::fflush(stdout);
    }
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::printf("soak: %zu of %llu valid (seeds %llu..%llu), %.1f s\n", passed, (unsigned long long)count,
                (unsigned long long)first, (unsigned long long)(first + count - 1), secs);
    for (const auto& [check, n] : byCheck) std::printf("  failed %-16s %zu\n", check.c_str(), n);
    std::printf("  levels:");
    for (const auto& [l, n] : levels) std::printf(" %d:%zu", l, n);
    std::printf("\n  largest max error %.3f voxels (seed %llu)\n", maxError, (unsigned long long)worstSeed);
    return passed == count ? 0 : 1;
}
