// Tests of mesh files: round trips in every format, foreign PLY/OBJ/OFF variants, atomic writes, errors.
#include "helpers.h"
#include "mesh_fixtures.h"
#include "vdb_isofit/errors.h"
#include "vdb_isofit/mesh_io.h"

#include <catch2/catch.hpp>

#include <cstring>
#include <filesystem>
#include <fstream>

using namespace vdb_isofit;
using namespace vdb_isofit::fixtures;
using vdb_isofit::test::temp_dir;
using vdb_isofit::test::temp_path;
namespace fs = std::filesystem;

namespace {


void write_text(const std::string& path, const std::string& text)
{
    std::ofstream out(path, std::ios::binary);
    out << text;
}

Mesh with_levels(Mesh m)
{
    m.vertexLevel.resize(m.points.size());
    for (size_t v = 0; v < m.points.size(); ++v) m.vertexLevel[v] = static_cast<int>(v % 5);
    return m;
}

void check_same(const Mesh& a, const Mesh& b, double tol)
{
    REQUIRE(a.points.size() == b.points.size());
    REQUIRE(a.triangles.size() == b.triangles.size());
    for (size_t v = 0; v < a.points.size(); ++v)
        for (int i = 0; i < 3; ++i) CHECK(a.points[v][i] == Approx(b.points[v][i]).margin(tol));
    for (size_t t = 0; t < a.triangles.size(); ++t) CHECK(a.triangles[t] == b.triangles[t]);
}

size_t files_in(const std::string& dir)
{
    size_t n = 0;
    for (const auto& e : fs::directory_iterator(dir)) (void)e, ++n;
    return n;
}

} // namespace

TEST_CASE("mesh format follows the extension", "[mesh_io]")
{
    CHECK(mesh_format_from_path("a/b.ply") == MeshFormat::Ply);
    CHECK(mesh_format_from_path("a/b.PLY") == MeshFormat::Ply);
    CHECK(mesh_format_from_path("x.obj") == MeshFormat::Obj);
    CHECK(mesh_format_from_path("x.Off") == MeshFormat::Off);
    CHECK_THROWS_AS(mesh_format_from_path("x.stl"), OptionError);
    CHECK_THROWS_AS(mesh_format_from_path("dir.ply/x"), OptionError);
    try {
        mesh_format_from_path("out.stl");
        FAIL("no exception");
    } catch (const OptionError& e) {
        const std::string msg = e.what();
        CHECK(msg.find(".ply") != std::string::npos);
        CHECK(msg.find(".obj") != std::string::npos);
        CHECK(msg.find(".off") != std::string::npos);
    }
    CHECK_THROWS_AS(write_mesh(temp_path("bad.stl"), tetrahedron()), OptionError);
    CHECK_FALSE(fs::exists(temp_path("bad.stl")));
}

TEST_CASE("mesh round trips through PLY, OBJ and OFF", "[mesh_io]")
{
    const Mesh m = with_levels(torus(16, 9, 20.0, 7.0));
    SECTION("binary PLY with level and normals")
    {
        const std::string p = temp_path("rt_bin.ply");
        WriteMeshOptions o;
        o.normals = true;
        write_mesh(p, m, o);
        // Exact size: header + V*(3+3 floats + int) + F*(1 + 3*4).
        const Mesh r = read_mesh(p);
        check_same(m, r, 1e-5);
        CHECK(r.vertexLevel == m.vertexLevel);
        CHECK(validate(r).ok());
        std::ifstream in(p, std::ios::binary);
        std::string all((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
        const size_t header = all.find("end_header\n") + 11;
        CHECK(all.find("format binary_little_endian 1.0") != std::string::npos);
        CHECK(all.find("property float nx") != std::string::npos);
        CHECK(all.find("property int level") != std::string::npos);
        CHECK(all.size() - header == m.points.size() * 28 + m.triangles.size() * 13);
        // The first vertex's normal of the torus (at u=0, v=0) points along +x.
        float nx;
        std::memcpy(&nx, all.data() + header + 12, 4);
        CHECK(nx == Approx(1.0).margin(1e-6));
    }
    SECTION("ascii PLY")
    {
        const std::string p = temp_path("rt_ascii.ply");
        WriteMeshOptions o;
        o.ascii = true;
        write_mesh(p, m, o);
        const Mesh r = read_mesh(p);
        check_same(m, r, 1e-5);
        CHECK(r.vertexLevel == m.vertexLevel);
    }
    SECTION("PLY without level")
    {
        const std::string p = temp_path("rt_nolevel.ply");
        WriteMeshOptions o;
        o.level = false;
        write_mesh(p, m, o);
        const Mesh r = read_mesh(p);
        check_same(m, r, 1e-5);
        CHECK(r.vertexLevel.empty());
    }
    SECTION("OBJ")
    {
        const std::string p = temp_path("rt.obj");
        write_mesh(p, m);
        check_same(m, read_mesh(p), 1e-9);
    }
    SECTION("OFF")
    {
        const std::string p = temp_path("rt.off");
        write_mesh(p, m);
        check_same(m, read_mesh(p), 1e-9);
    }
    SECTION("empty mesh")
    {
        const std::string p = temp_path("empty.ply");
        write_mesh(p, Mesh());
        const Mesh r = read_mesh(p);
        CHECK(r.points.empty());
        CHECK(r.triangles.empty());
    }
}

TEST_CASE("read foreign PLY variants: double coordinates, uint lists, polygons, other elements", "[mesh_io]")
{
    SECTION("ascii with double xyz, extra properties, a quad and an edge element")
    {
        const std::string p = temp_path("foreign_ascii.ply");
        write_text(p, "ply\r\nformat ascii 1.0\r\ncomment made by hand\r\nelement vertex 5\r\n"
                      "property double x\r\nproperty double y\r\nproperty double z\r\nproperty uchar red\r\n"
                      "element face 2\r\nproperty list uint int vertex_index\r\nproperty float quality\r\n"
                      "element edge 1\r\nproperty int vertex1\r\nproperty int vertex2\r\nend_header\r\n"
                      "0 0 0 255\r\n1 0 0 0\r\n1 1 0 0\r\n0 1 0 0\r\n0.5 0.5 1 7\r\n"
                      "4 0 1 2 3 0.5\r\n3 0 1 4 1.0\r\n0 1\r\n");
        const Mesh r = read_mesh(p);
        REQUIRE(r.points.size() == 5);
        CHECK(r.points[4] == Vec3(0.5, 0.5, 1.0));
        REQUIRE(r.triangles.size() == 3); // quad as a fan of two
        CHECK(r.triangles[0] == Tri{0, 1, 2});
        CHECK(r.triangles[1] == Tri{0, 2, 3});
        CHECK(r.triangles[2] == Tri{0, 1, 4});
    }
    SECTION("binary little-endian with double xyz and int-count lists")
    {
        std::string s = "ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty double x\n"
                        "property double y\nproperty double z\nelement face 4\n"
                        "property list int uint vertex_indices\nend_header\n";
        const Mesh t = tetrahedron();
        for (const Vec3& v : t.points)
            for (int i = 0; i < 3; ++i) {
                const double d = v[i];
                s.append(reinterpret_cast<const char*>(&d), 8);
            }
        for (const Tri& f : t.triangles) {
            const int32_t n = 3;
            s.append(reinterpret_cast<const char*>(&n), 4);
            for (int i = 0; i < 3; ++i) {
                const uint32_t k = static_cast<uint32_t>(f[i]);
                s.append(reinterpret_cast<const char*>(&k), 4);
            }
        }
        const std::string p = temp_path("foreign_bin.ply");
        write_text(p, s);
        check_same(t, read_mesh(p), 0.0);
        // Truncated data is an input error, not a crash.
        write_text(p, s.substr(0, s.size() - 5));
        CHECK_THROWS_AS(read_mesh(p), InputError);
    }
    SECTION("binary big-endian float")
    {
        std::string s = "ply\nformat binary_big_endian 1.0\nelement vertex 4\nproperty float x\n"
                        "property float y\nproperty float z\nelement face 4\n"
                        "property list uchar int vertex_indices\nend_header\n";
        auto be = [&s](const void* p, size_t n) {
            const char* c = static_cast<const char*>(p);
            for (size_t i = 0; i < n; ++i) s.push_back(c[n - 1 - i]);
        };
        const Mesh t = tetrahedron();
        for (const Vec3& v : t.points)
            for (int i = 0; i < 3; ++i) {
                const float f = static_cast<float>(v[i]);
                be(&f, 4);
            }
        for (const Tri& f : t.triangles) {
            s.push_back(3);
            for (int i = 0; i < 3; ++i) be(&f[i], 4);
        }
        const std::string p = temp_path("foreign_be.ply");
        write_text(p, s);
        check_same(t, read_mesh(p), 0.0);
    }
}

TEST_CASE("read OBJ and OFF variants", "[mesh_io]")
{
    const std::string obj = temp_path("foreign.obj");
    write_text(obj, "# comment\nmtllib x.mtl\nv 0 0 0\nv 1 0 0\nvt 0 0\nv 1 1 0\nv 0 1 0\nvn 0 0 1\n"
                    "f 1/1/1 2/1/1 3/1/1 4/1/1\nf -4//1 -2//1 -1//1\n");
    const Mesh a = read_mesh(obj);
    REQUIRE(a.points.size() == 4);
    REQUIRE(a.triangles.size() == 3);
    CHECK(a.triangles[1] == Tri{0, 2, 3});
    CHECK(a.triangles[2] == Tri{0, 2, 3});

    const std::string off = temp_path("foreign.off");
    write_text(off, "OFF # header comment\n# a comment line\n4 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n"
                    "\n4 0 1 2 3 255 0 0\n3 0 2 3\n");
    const Mesh b = read_mesh(off);
    REQUIRE(b.points.size() == 4);
    REQUIRE(b.triangles.size() == 3);
    CHECK(b.triangles[2] == Tri{0, 2, 3});

    write_text(off, "OFF\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 9\n");
    CHECK_THROWS_AS(read_mesh(off), InputError); // index out of range
    write_text(obj, "v 0 0 0\nf 1 2 3\n");
    CHECK_THROWS_AS(read_mesh(obj), InputError);
    CHECK_THROWS_AS(read_mesh(temp_path("does_not_exist.ply")), InputError);
    const std::string notply = temp_path("notply.ply");
    write_text(notply, "solid x\n");
    CHECK_THROWS_AS(read_mesh(notply), InputError);
}

TEST_CASE("writes are atomic: failures leave no file, success leaves no temporary", "[mesh_io]")
{
    const std::string dir = temp_dir() + "/atomic";
    fs::remove_all(dir);
    fs::create_directories(dir);
    const std::string p = dir + "/out.ply";
    write_mesh(p, octahedron());
    write_mesh(p, torus()); // overwrite
    CHECK(files_in(dir) == 1);
    CHECK(read_mesh(p).triangles.size() == torus().triangles.size());

    const std::string missing = dir + "/no/such/dir/out.ply";
    try {
        write_mesh(missing, octahedron());
        FAIL("no exception");
    } catch (const OutputError& e) {
        CHECK(std::string(e.what()).find(missing) != std::string::npos);
    }
    CHECK(files_in(dir) == 1);

    // A directory in the way of the rename: the write fails and removes its temporary.
    fs::create_directories(dir + "/taken.obj");
    fs::create_directories(dir + "/taken.obj/x");
    CHECK_THROWS_AS(write_mesh(dir + "/taken.obj", octahedron()), OutputError);
    CHECK(files_in(dir) == 2);
}
