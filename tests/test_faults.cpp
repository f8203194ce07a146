// Faults (issue 11): a write that fails mid-file (disk full), a full file system, SIGINT/SIGTERM during a
// write and during CLI runs, NaN and infinite voxels. Every output must be complete or absent, never
// partial, and no temporary file may be left.
#include "helpers.h"
#include "mesh_fixtures.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/fit.h"
#include "vdb_isofit/mesh_io.h"
#include "vdb_isofit/output_file.h"
#include "vdb_isofit/stats.h"
#include "vdb_isofit/vdb_io.h"
#include "vdb_isofit/volume.h"

#include <catch2/catch.hpp>
#include <openvdb/openvdb.h>

#include <cerrno>
#include <chrono>
#include <csignal>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <thread>

#include <sys/wait.h>
#include <unistd.h>

using namespace vdb_isofit;
using namespace vdb_isofit::test;
namespace fs = std::filesystem;

namespace {

long g_budget = 0;  // bytes the injected writer accepts before the "disk" is full

long full_after_budget(int fd, const void* data, size_t size)
{
    if (g_budget <= 0) {
        errno = ENOSPC;
        return -1;
    }
    const long n = long(std::min<size_t>(size, size_t(g_budget)));
    g_budget -= n;
    return long(::write(fd, data, size_t(n)));
}

/// Injects full_after_budget for its lifetime.
struct DiskFullAfter
{
    explicit DiskFullAfter(long bytes)
    {
        g_budget = bytes;
        testing::set_write_function(full_after_budget);
    }
    ~DiskFullAfter() { testing::set_write_function(nullptr); }
};

std::vector<std::string> entries(const std::string& dir)
{
    std::vector<std::string> v;
    for (const auto& e : fs::directory_iterator(dir)) v.push_back(e.path().filename().string());
    std::sort(v.begin(), v.end());
    return v;
}

std::string slurp(const std::string& path)
{
    std::ifstream in(path, std::ios::binary);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
}

Mesh big_mesh() { return fixtures::torus(96, 64); }

/// Every kind of output, each written to `dir`: a message naming the cause for each that fails.
struct Writers
{
    std::string dir;
    Volume vol = make_volume(make_level_set_grid(standard_shape(ShapeKind::Sphere, 32), 1.0));
    void mesh(const std::string& ext) { write_mesh(dir + "/out." + ext, big_mesh()); }
    void stats()
    {
        FitStats st;
        st.input = std::string(4000, 'x');  // a few KiB of JSON
        write_stats_json(dir + "/out.json", st);
    }
    void pyramid() { write_pyramid(dir + "/out.vdb", vol, {vol.phi}, {}); }
};

} // namespace

TEST_CASE("a write failing mid-file (ENOSPC) throws a clear OutputError and leaves no file", "[faults]")
{
    Writers w;
    w.dir = temp_dir();
    const std::vector<std::pair<std::string, std::function<void()>>> outputs = {
        {"out.ply", [&] { w.mesh("ply"); }}, {"out.obj", [&] { w.mesh("obj"); }}, {"out.off", [&] { w.mesh("off"); }},
        {"out.json", [&] { w.stats(); }},    {"out.vdb", [&] { w.pyramid(); }}};
    for (const auto& [name, write] : outputs) {
        for (const long budget : {0L, 100L, 3000L}) {
            INFO(name << ", disk full after " << budget << " bytes");
            {
                DiskFullAfter full(budget);
                try {
                    write();
                    FAIL("no exception");
                } catch (const OutputError& e) {
                    const std::string msg = e.what();
                    INFO(msg);
                    CHECK(msg.find(name) != std::string::npos);
                    CHECK(msg.find("No space left on device") != std::string::npos);
                    CHECK(msg.find('\n') == std::string::npos);
                }
            }
            CHECK(entries(w.dir).empty()); // neither the output nor a temporary
        }
        // With an old output in place, a failed write keeps it as it was.
        write();
        const std::string before = slurp(w.dir + "/" + name);
        {
            DiskFullAfter full(1000);
            CHECK_THROWS_AS(write(), OutputError);
        }
        CHECK(slurp(w.dir + "/" + name) == before);
        CHECK(entries(w.dir) == std::vector<std::string>{name});
        fs::remove(w.dir + "/" + name);
    }
    // The written pyramid is a whole .vdb (the archive goes through the checked stream).
    w.pyramid();
    VolumeOptions vo; // level 0 is the file's first grid (named density or surface, vdb_io.h)
    const Volume back = read_volume(w.dir + "/out.vdb", vo);
    CHECK(back.activeVoxels == w.vol.activeVoxels);
}

TEST_CASE("a full file system (small tmpfs) gives ENOSPC errors and leaves no file", "[faults]")
{
    const std::string dir = temp_path("small_fs");
    fs::create_directories(dir);
    if (::geteuid() != 0 || std::system(("mount -t tmpfs -o size=64k tmpfs '" + dir + "' 2>/dev/null").c_str()) != 0) {
        WARN("cannot mount a tmpfs here (needs root); the injected ENOSPC test covers the same path");
        return;
    }
    struct Unmount
    {
        std::string dir;
        ~Unmount() { std::system(("umount '" + dir + "'").c_str()); }
    } unmount{dir};
    Writers w;
    w.dir = dir;
    for (const std::string ext : {"ply", "obj"}) {
        try {
            w.mesh(ext); // ~1 MB of mesh on a 64 KiB file system
            FAIL("no exception");
        } catch (const OutputError& e) {
            INFO(e.what());
            CHECK(std::string(e.what()).find("No space left on device") != std::string::npos);
        }
        CHECK(entries(dir).empty());
    }
    w.stats(); // small outputs still fit
    CHECK(entries(dir) == std::vector<std::string>{"out.json"});
}

TEST_CASE("SIGINT or SIGTERM during a write removes the temporary file", "[faults]")
{
    for (const int sig : {SIGINT, SIGTERM}) {
        const std::string out = temp_path("interrupted.ply");
        int fds[2];
        REQUIRE(::pipe(fds) == 0);
        const pid_t pid = ::fork();
        REQUIRE(pid >= 0);
        if (pid == 0) { // child: half a file written, then wait for the signal
            ::close(fds[0]);
            install_signal_cleanup();
            OutputFile f(out);
            f.write("ply\n", 4);
            const std::string tmp = f.tempPath() + "\n";
            if (::write(fds[1], tmp.data(), tmp.size()) != ssize_t(tmp.size())) ::_exit(3);
            for (;;) ::pause();
        }
        ::close(fds[1]);
        std::string tmp;
        char c;
        while (::read(fds[0], &c, 1) == 1 && c != '\n') tmp += c;
        ::close(fds[0]);
        INFO("signal " << sig << ", temporary " << tmp);
        REQUIRE(!tmp.empty());
        CHECK(fs::exists(tmp));
        ::kill(pid, sig);
        int status = 0;
        REQUIRE(::waitpid(pid, &status, 0) == pid);
        CHECK(WIFSIGNALED(status));
        CHECK(WTERMSIG(status) == sig);  // the handler re-raised: the process ended as by the signal
        CHECK(!fs::exists(tmp));
        CHECK(!fs::exists(out));
        CHECK(entries(temp_dir()).empty());
    }
}

TEST_CASE("SIGINT or SIGTERM sent to the CLI during a run leaves no temporary file", "[faults][cli]")
{
    const std::string in = temp_path("signal_in.vdb");
    {
        openvdb::GridPtrVec grids{make_fog_grid(standard_shape(ShapeKind::Torus, 96), 1.0)};
        write_vdb(in, openvdb::GridCPtrVec(grids.begin(), grids.end()));
    }
    const std::string outDir = temp_path("signal_out");
    auto run = [&](const std::string& prefix) {
        fs::remove_all(outDir);
        fs::create_directories(outDir);
        const std::string cmd = prefix + " \"" + VDB_ISOFIT_CLI + "\" \"" + in + "\" --iso 500 --quiet -o \"" + outDir +
                                "/m.ply\" --stats \"" + outDir + "/s.json\" --write-pyramid \"" + outDir +
                                "/p.vdb\" --base-mesh \"" + outDir + "/b.obj\" >/dev/null 2>&1";
        return std::system(cmd.c_str());
    };
    const auto t0 = std::chrono::steady_clock::now();
    REQUIRE(run("") == 0);
    const double whole = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    // Signals at 12 moments spread over a whole run (the writes come last; the later delays land in them
    // or after), alternating SIGINT and SIGTERM: whatever the moment, only complete outputs remain.
    int interrupted = 0;
    for (int k = 1; k <= 12; ++k) {
        const double delay = whole * (0.5 + 0.05 * k);
        const char* sig = k % 2 ? "INT" : "TERM";
        std::ostringstream prefix;
        prefix << "timeout -s " << sig << " " << delay;
        const int rc = run(prefix.str());
        interrupted += WIFEXITED(rc) && WEXITSTATUS(rc) == 124;
        INFO("SIG" << sig << " after " << delay << " s (run " << whole << " s): status " << rc);
        for (const std::string& e : entries(outDir)) {
            INFO(e);
            CHECK(e.find(".tmp") == std::string::npos);
        }
        if (fs::exists(outDir + "/m.ply")) CHECK(read_mesh(outDir + "/m.ply").triangleCount() > 0);
    }
    INFO(interrupted << " of 12 runs interrupted");
    CHECK(interrupted >= 1);
}

TEST_CASE("NaN and infinite voxels are refused with the count and the first position", "[faults][volume]")
{
    const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
    for (const bool fog : {true, false}) {
        const TestShape shape = standard_shape(ShapeKind::Sphere, 32);
        auto clean = fog ? make_fog_grid(shape, 1.0) : make_level_set_grid(shape, 1.0);
        INFO((fog ? "fog" : "level set"));
        CHECK_NOTHROW(make_volume(clean));
        for (const float bad : {nan, inf, -inf}) {
            auto g = clean->deepCopy();
            g->tree().setValue(openvdb::Coord(3, -2, 1), bad);
            g->tree().setValue(openvdb::Coord(1, 5, 0), bad);
            g->tree().setValueOff(openvdb::Coord(9, 9, 9), bad); // inactive values count too
            try {
                make_volume(g);
                FAIL("no exception");
            } catch (const InputError& e) {
                const std::string msg = e.what();
                INFO(msg);
                CHECK(msg.find("3 NaN or infinite value(s)") != std::string::npos);
                CHECK(msg.find("(1, 5, 0)") != std::string::npos); // lexicographically first
                CHECK(msg.find('\n') == std::string::npos);
            }
        }
        // A NaN tile (no leaf) is counted with its voxels; a NaN background is named as such.
        auto tiled = clean->deepCopy();
        tiled->tree().addTile(1, openvdb::Coord(800, 800, 800), nan, true);
        CHECK_THROWS_WITH(make_volume(tiled), Catch::Contains("512 NaN or infinite value(s)") &&
                                                  Catch::Contains("(800, 800, 800)"));
        auto bg = openvdb::FloatGrid::create(nan);
        bg->setTransform(clean->transform().copy());
        bg->setGridClass(clean->getGridClass());
        bg->tree().setValue(openvdb::Coord(0), 1.0f);
        CHECK_THROWS_WITH(make_volume(bg), Catch::Contains("non-finite background"));
    }
}
