#include "vdb_isofit/mesh_io.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/output_file.h"
#include "vdb_isofit/printable.h"

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstdarg>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>

#include <sys/stat.h>
#include <unistd.h>

namespace vdb_isofit {

namespace {

std::string lower(std::string s)
{
    for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    return s;
}

// ---------------------------------------------------------------------------------------------------
// Writing

void append_raw(std::string& buf, const void* p, size_t n) { buf.append(static_cast<const char*>(p), n); }

template <typename T>
void append_le(std::string& buf, T v)
{
    // x86/ARM hosts are little-endian; a big-endian host would need a swap here.
    static_assert(sizeof(T) <= 8, "scalar");
    append_raw(buf, &v, sizeof(T));
}

void appendf(std::string& buf, const char* fmt, ...) __attribute__((format(printf, 2, 3)));
void appendf(std::string& buf, const char* fmt, ...)
{
    char tmp[256];
    va_list ap;
    va_start(ap, fmt);
    const int n = std::vsnprintf(tmp, sizeof tmp, fmt, ap);
    va_end(ap);
    if (n > 0) buf.append(tmp, std::min<size_t>(static_cast<size_t>(n), sizeof tmp - 1));
}

/// Comment text on one line: a newline would end the comment and corrupt the header.
std::string one_line(std::string s)
{
    for (char& c : s)
        if (c == '\n' || c == '\r') c = ' ';
    return s;
}

std::string encode_ply(const Mesh& mesh, const WriteMeshOptions& o)
{
    const bool withLevel = o.level && mesh.vertexLevel.size() == mesh.points.size() && !mesh.points.empty();
    std::vector<Vec3> normals;
    if (o.normals) normals = vertex_normals(mesh);
    std::string buf;
    buf.reserve(256 + mesh.points.size() * (o.ascii ? 48 : 28) + mesh.triangles.size() * (o.ascii ? 24 : 13));
    buf += "ply\n";
    buf += o.ascii ? "format ascii 1.0\n" : "format binary_little_endian 1.0\n";
    buf += "comment vdb_isofit\n";
    for (const std::string& c : o.comments) buf += "comment " + one_line(c) + "\n";
    appendf(buf, "element vertex %zu\n", mesh.points.size());
    buf += "property float x\nproperty float y\nproperty float z\n";
    if (o.normals) buf += "property float nx\nproperty float ny\nproperty float nz\n";
    if (withLevel) buf += "property int level\n";
    appendf(buf, "element face %zu\n", mesh.triangles.size());
    buf += "property list uchar int vertex_indices\nend_header\n";
    for (size_t v = 0; v < mesh.points.size(); ++v) {
        const Vec3& p = mesh.points[v];
        if (o.ascii) {
            appendf(buf, "%.9g %.9g %.9g", static_cast<float>(p.x()), static_cast<float>(p.y()),
                static_cast<float>(p.z()));
            if (o.normals)
                appendf(buf, " %.9g %.9g %.9g", static_cast<float>(normals[v].x()),
                    static_cast<float>(normals[v].y()), static_cast<float>(normals[v].z()));
            if (withLevel) appendf(buf, " %d", mesh.vertexLevel[v]);
            buf += '\n';
        } else {
            for (int i = 0; i < 3; ++i) append_le(buf, static_cast<float>(p[i]));
            if (o.normals)
                for (int i = 0; i < 3; ++i) append_le(buf, static_cast<float>(normals[v][i]));
            if (withLevel) append_le(buf, static_cast<int32_t>(mesh.vertexLevel[v]));
        }
    }
    for (const Tri& t : mesh.triangles) {
        if (o.ascii) {
            appendf(buf, "3 %d %d %d\n", t[0], t[1], t[2]);
        } else {
            append_le(buf, static_cast<uint8_t>(3));
            for (int i = 0; i < 3; ++i) append_le(buf, static_cast<int32_t>(t[i]));
        }
    }
    return buf;
}

std::string encode_obj(const Mesh& mesh, const WriteMeshOptions& o)
{
    std::string buf;
    buf.reserve(mesh.points.size() * 44 + mesh.triangles.size() * 24 + 64);
    appendf(buf, "# vdb_isofit: %zu vertices, %zu triangles\n", mesh.points.size(), mesh.triangles.size());
    for (const std::string& c : o.comments) buf += "# " + one_line(c) + "\n";
    for (const Vec3& p : mesh.points) appendf(buf, "v %.12g %.12g %.12g\n", p.x(), p.y(), p.z());
    for (const Tri& t : mesh.triangles) appendf(buf, "f %d %d %d\n", t[0] + 1, t[1] + 1, t[2] + 1);
    return buf;
}

std::string encode_off(const Mesh& mesh)
{
    std::string buf;
    buf.reserve(mesh.points.size() * 42 + mesh.triangles.size() * 24 + 64);
    appendf(buf, "OFF\n%zu %zu 0\n", mesh.points.size(), mesh.triangles.size());
    for (const Vec3& p : mesh.points) appendf(buf, "%.12g %.12g %.12g\n", p.x(), p.y(), p.z());
    for (const Tri& t : mesh.triangles) appendf(buf, "3 %d %d %d\n", t[0], t[1], t[2]);
    return buf;
}

// ---------------------------------------------------------------------------------------------------
// Reading

[[noreturn]] void bad(const std::string& path, const std::string& what)
{
    throw InputError("cannot read mesh " + path + ": " + printable(what)); // `what` may quote file lines
}

std::string slurp(const std::string& path)
{
    std::ifstream in(path, std::ios::binary);
    if (!in) bad(path, std::string(std::strerror(errno)));
    std::ostringstream ss;
    ss << in.rdbuf();
    if (in.bad()) bad(path, "read error");
    return ss.str();
}

// Append the polygon as a fan of triangles (0, i, i+1), which keeps the polygon's winding.
void add_polygon(Mesh& m, const std::vector<int>& poly, const std::string& path)
{
    if (poly.size() < 3) bad(path, "a face has fewer than 3 vertices");
    const int n = static_cast<int>(m.points.size());
    for (int v : poly)
        if (v < 0 || v >= n) bad(path, "face index " + std::to_string(v) + " out of range");
    for (size_t i = 1; i + 1 < poly.size(); ++i) m.triangles.push_back(Tri{poly[0], poly[i], poly[i + 1]});
}

enum class Scalar { I8, U8, I16, U16, I32, U32, F32, F64, None };

Scalar scalar_of(const std::string& s)
{
    if (s == "char" || s == "int8") return Scalar::I8;
    if (s == "uchar" || s == "uint8") return Scalar::U8;
    if (s == "short" || s == "int16") return Scalar::I16;
    if (s == "ushort" || s == "uint16") return Scalar::U16;
    if (s == "int" || s == "int32") return Scalar::I32;
    if (s == "uint" || s == "uint32") return Scalar::U32;
    if (s == "float" || s == "float32") return Scalar::F32;
    if (s == "double" || s == "float64") return Scalar::F64;
    return Scalar::None;
}

size_t size_of(Scalar s)
{
    switch (s) {
    case Scalar::I8: case Scalar::U8: return 1;
    case Scalar::I16: case Scalar::U16: return 2;
    case Scalar::I32: case Scalar::U32: case Scalar::F32: return 4;
    case Scalar::F64: return 8;
    default: return 0;
    }
}

struct PlyProperty
{
    std::string name;
    Scalar type = Scalar::None;   // value type (for lists, the item type)
    Scalar countType = Scalar::None; // None unless a list
};

struct PlyElement
{
    std::string name;
    size_t count = 0;
    std::vector<PlyProperty> props;
};

// Sequential reader of PLY values in one of the three encodings.
class PlyCursor
{
public:
    PlyCursor(const std::string& data, size_t pos, int format, const std::string& path)
        : mData(data), mPos(pos), mFormat(format), mPath(path) {}

    size_t left() const { return mData.size() - mPos; }
    bool ascii() const { return mFormat == 0; }

    /// A list's length: a whole number no larger than the bytes left (each item takes at least one).
    size_t readCount(Scalar s)
    {
        const double n = read(s);
        if (!(n >= 0.0) || n != std::floor(n) || n > double(left()))
            bad(mPath, "a list length of " + std::to_string(n) + " does not fit in the file");
        return static_cast<size_t>(n);
    }

    double read(Scalar s)
    {
        if (mFormat == 0) return readAscii();
        const size_t n = size_of(s);
        if (mPos + n > mData.size()) bad(mPath, "file is truncated");
        unsigned char b[8];
        std::memcpy(b, mData.data() + mPos, n);
        mPos += n;
        if (mFormat == 2) std::reverse(b, b + n);
        switch (s) {
        case Scalar::I8: { int8_t v; std::memcpy(&v, b, 1); return v; }
        case Scalar::U8: { uint8_t v; std::memcpy(&v, b, 1); return v; }
        case Scalar::I16: { int16_t v; std::memcpy(&v, b, 2); return v; }
        case Scalar::U16: { uint16_t v; std::memcpy(&v, b, 2); return v; }
        case Scalar::I32: { int32_t v; std::memcpy(&v, b, 4); return v; }
        case Scalar::U32: { uint32_t v; std::memcpy(&v, b, 4); return v; }
        case Scalar::F32: { float v; std::memcpy(&v, b, 4); return v; }
        case Scalar::F64: { double v; std::memcpy(&v, b, 8); return v; }
        default: bad(mPath, "unknown property type");
        }
    }

private:
    double readAscii()
    {
        while (mPos < mData.size() && std::isspace(static_cast<unsigned char>(mData[mPos]))) ++mPos;
        if (mPos >= mData.size()) bad(mPath, "file is truncated");
        const char* begin = mData.c_str() + mPos;
        char* end = nullptr;
        const double v = std::strtod(begin, &end);
        if (end == begin) bad(mPath, "expected a number in the data section");
        mPos += static_cast<size_t>(end - begin);
        return v;
    }

    const std::string& mData;
    size_t mPos;
    int mFormat; // 0 ascii, 1 binary LE, 2 binary BE
    const std::string& mPath;
};

Mesh read_ply(const std::string& path, const std::string& data)
{
    size_t pos = 0;
    auto nextLine = [&](std::string& line) {
        if (pos >= data.size()) return false;
        size_t e = data.find('\n', pos);
        if (e == std::string::npos) e = data.size();
        line = data.substr(pos, e - pos);
        if (!line.empty() && line.back() == '\r') line.pop_back();
        pos = std::min(e + 1, data.size());
        return true;
    };
    std::string line;
    if (!nextLine(line) || line != "ply") bad(path, "not a PLY file (no 'ply' magic)");
    int format = -1;
    std::vector<PlyElement> elements;
    bool ended = false;
    while (nextLine(line)) {
        std::istringstream ss(line);
        std::string key;
        ss >> key;
        if (key == "format") {
            std::string f;
            ss >> f;
            format = f == "ascii" ? 0 : f == "binary_little_endian" ? 1 : f == "binary_big_endian" ? 2 : -1;
            if (format < 0) bad(path, "unknown PLY format '" + f + "'");
        } else if (key == "element") {
            PlyElement e;
            ss >> e.name >> e.count;
            if (!ss) bad(path, "malformed element line '" + line + "'");
            elements.push_back(e);
        } else if (key == "property") {
            if (elements.empty()) bad(path, "property before any element");
            PlyProperty p;
            std::string t;
            ss >> t;
            if (t == "list") {
                std::string ct, it;
                ss >> ct >> it >> p.name;
                p.countType = scalar_of(ct);
                p.type = scalar_of(it);
                if (p.countType == Scalar::None || p.type == Scalar::None)
                    bad(path, "unknown list type in '" + line + "'");
            } else {
                p.type = scalar_of(t);
                ss >> p.name;
                if (p.type == Scalar::None) bad(path, "unknown property type in '" + line + "'");
            }
            elements.back().props.push_back(p);
        } else if (key == "end_header") {
            ended = true;
            break;
        } // comment, obj_info and anything else: ignored
    }
    if (!ended) bad(path, "PLY header has no end_header");
    if (format < 0) bad(path, "PLY header has no format line");

    Mesh m;
    PlyCursor cur(data, pos, format, path);
    bool haveVertices = false;
    for (const PlyElement& e : elements) {
        // Bounded reading: an element takes at least one byte per value in binary, two in ASCII (a digit
        // and a separator), so its count cannot exceed what the rest of the file holds; checked before
        // anything is allocated for it.
        size_t minBytes = 0;
        for (const PlyProperty& p : e.props)
            minBytes += cur.ascii() ? 2 : size_of(p.countType != Scalar::None ? p.countType : p.type);
        if (e.count > 0 && e.count > (cur.left() + 1) / std::max<size_t>(minBytes, 1))
            bad(path, "element '" + e.name + "' announces " + std::to_string(e.count) + " entries, more than the " +
                          std::to_string(cur.left()) + " bytes left can hold (truncated or corrupt)");
        if (e.name == "vertex") {
            int ix = -1, iy = -1, iz = -1, il = -1;
            for (size_t i = 0; i < e.props.size(); ++i) {
                const PlyProperty& p = e.props[i];
                if (p.countType != Scalar::None) continue;
                if (p.name == "x") ix = static_cast<int>(i);
                if (p.name == "y") iy = static_cast<int>(i);
                if (p.name == "z") iz = static_cast<int>(i);
                if (p.name == "level") il = static_cast<int>(i);
            }
            if (ix < 0 || iy < 0 || iz < 0) bad(path, "vertex element lacks x, y or z");
            m.points.resize(e.count);
            if (il >= 0) m.vertexLevel.resize(e.count);
            std::vector<double> vals(e.props.size());
            for (size_t v = 0; v < e.count; ++v) {
                for (size_t i = 0; i < e.props.size(); ++i) {
                    const PlyProperty& p = e.props[i];
                    if (p.countType != Scalar::None) {
                        const size_t n = cur.readCount(p.countType);
                        for (size_t k = 0; k < n; ++k) cur.read(p.type);
                    } else {
                        vals[i] = cur.read(p.type);
                    }
                }
                m.points[v] = Vec3(vals[ix], vals[iy], vals[iz]);
                if (il >= 0) {
                    if (!(std::abs(vals[il]) < 1e9)) bad(path, "vertex " + std::to_string(v) + " has a level out of range");
                    m.vertexLevel[v] = static_cast<int>(std::lround(vals[il]));
                }
            }
            haveVertices = true;
        } else if (e.name == "face") {
            if (!haveVertices) bad(path, "face element before the vertex element");
            std::vector<int> poly;
            bool found = false;
            for (const PlyProperty& p : e.props)
                if (p.countType != Scalar::None && (p.name == "vertex_indices" || p.name == "vertex_index"))
                    found = true;
            if (!found) bad(path, "face element has no vertex_indices list");
            m.triangles.reserve(e.count);
            for (size_t f = 0; f < e.count; ++f) {
                for (const PlyProperty& p : e.props) {
                    const bool isIdx = p.name == "vertex_indices" || p.name == "vertex_index";
                    if (p.countType != Scalar::None) {
                        const double nd = cur.read(p.countType);
                        // !(in range): a float count type can hold NaN (ply fuzz target, UBSan: NaN cast to size_t)
                        if (!(nd >= 0 && nd <= 1e6)) bad(path, "implausible face size");
                        const size_t n = static_cast<size_t>(nd);
                        if (isIdx) poly.resize(n);
                        for (size_t k = 0; k < n; ++k) {
                            const double x = cur.read(p.type);
                            if (isIdx && !(x >= 0.0 && x < 2147483647.0))
                                bad(path, "face index " + std::to_string(x) + " out of range");
                            if (isIdx) poly[k] = static_cast<int>(x);
                        }
                    } else {
                        cur.read(p.type);
                    }
                }
                add_polygon(m, poly, path);
            }
        } else {
            // Skip elements we do not use (edges, materials, ...), value by value.
            for (size_t k = 0; k < e.count; ++k)
                for (const PlyProperty& p : e.props) {
                    if (p.countType != Scalar::None) {
                        const size_t n = cur.readCount(p.countType);
                        for (size_t j = 0; j < n; ++j) cur.read(p.type);
                    } else {
                        cur.read(p.type);
                    }
                }
        }
    }
    if (!haveVertices) bad(path, "PLY file has no vertex element");
    return m;
}

Mesh read_obj(const std::string& path, const std::string& data)
{
    Mesh m;
    std::istringstream in(data);
    std::string line;
    std::vector<int> poly;
    size_t lineNo = 0;
    while (std::getline(in, line)) {
        ++lineNo;
        if (line.size() < 2) continue;
        if (line[0] == 'v' && std::isspace(static_cast<unsigned char>(line[1]))) {
            double x, y, z;
            if (std::sscanf(line.c_str() + 1, "%lf %lf %lf", &x, &y, &z) != 3)
                bad(path, "malformed vertex on line " + std::to_string(lineNo));
            m.points.emplace_back(x, y, z);
        } else if (line[0] == 'f' && std::isspace(static_cast<unsigned char>(line[1]))) {
            poly.clear();
            std::istringstream ss(line.substr(2));
            std::string tok;
            while (ss >> tok) {
                // "i", "i/t", "i//n", "i/t/n": the vertex index is the first part; negative is relative.
                const long idx = std::strtol(tok.c_str(), nullptr, 10);
                if (idx == 0 || idx > 2147483647L || idx < -2147483647L)
                    bad(path, "bad face index on line " + std::to_string(lineNo));
                poly.push_back(idx > 0 ? static_cast<int>(idx - 1)
                                       : static_cast<int>(static_cast<long>(m.points.size()) + idx));
            }
            add_polygon(m, poly, path);
        }
    }
    return m;
}

Mesh read_off(const std::string& path, const std::string& data)
{
    // Tokens with '#' comments removed.
    std::istringstream in(data);
    std::string line, all;
    bool first = true;
    while (std::getline(in, line)) {
        const size_t hash = line.find('#');
        if (hash != std::string::npos) line.resize(hash);
        if (first) {
            std::istringstream ss(line);
            std::string magic;
            if (!(ss >> magic)) continue;
            first = false;
            if (magic.size() < 3 || magic.compare(magic.size() - 3, 3, "OFF") != 0)
                bad(path, "not an OFF file (no OFF magic)");
            if (magic != "OFF") bad(path, "OFF variant '" + magic + "' is not supported (plain OFF only)");
            std::string rest;
            std::getline(ss, rest);
            all += rest + "\n";
            continue;
        }
        all += line + "\n";
    }
    std::istringstream ss(all);
    long nv, nf, ne;
    if (!(ss >> nv >> nf >> ne) || nv < 0 || nf < 0) bad(path, "missing OFF counts");
    // Bounded reading: a vertex takes at least 6 characters ("0 0 0\n"), a face at least 8 ("3 0 1 2\n").
    if (uint64_t(nv) > all.size() / 6 || uint64_t(nf) > all.size() / 8)
        bad(path, "the OFF counts (" + std::to_string(nv) + " vertices, " + std::to_string(nf) +
                      " faces) do not fit in the file's " + std::to_string(data.size()) + " bytes (truncated or corrupt)");
    Mesh m;
    m.points.resize(static_cast<size_t>(nv));
    for (long v = 0; v < nv; ++v) {
        double x, y, z;
        if (!(ss >> x >> y >> z)) bad(path, "file is truncated in the vertex list");
        m.points[v] = Vec3(x, y, z);
    }
    std::vector<int> poly;
    std::string rest;
    std::getline(ss, rest);
    for (long f = 0; f < nf; ++f) {
        if (!std::getline(ss, rest)) bad(path, "file is truncated in the face list");
        std::istringstream ls(rest);
        long n;
        if (!(ls >> n)) { --f; continue; } // blank line
        if (n < 0 || uint64_t(n) > rest.size()) bad(path, "face " + std::to_string(f) + " has an impossible size");
        poly.resize(static_cast<size_t>(n));
        for (long k = 0; k < n; ++k)
            if (!(ls >> poly[k])) bad(path, "face " + std::to_string(f) + " is incomplete");
        add_polygon(m, poly, path); // trailing colour values are ignored
    }
    return m;
}

} // namespace

MeshFormat mesh_format_from_path(const std::string& path)
{
    const size_t dot = path.find_last_of('.');
    const size_t slash = path.find_last_of('/');
    const std::string ext =
        (dot == std::string::npos || (slash != std::string::npos && dot < slash)) ? "" : lower(path.substr(dot));
    if (ext == ".ply") return MeshFormat::Ply;
    if (ext == ".obj") return MeshFormat::Obj;
    if (ext == ".off") return MeshFormat::Off;
    throw OptionError("unsupported mesh file extension '" + ext + "' in " + path +
                      ": use .ply, .obj or .off");
}

void write_mesh(const std::string& path, const Mesh& mesh, const WriteMeshOptions& options)
{
    const MeshFormat format = mesh_format_from_path(path);
    const int n = static_cast<int>(mesh.points.size());
    for (const Tri& t : mesh.triangles)
        for (int v : t)
            if (v < 0 || v >= n)
                throw InternalError("write_mesh: triangle index " + std::to_string(v) + " out of range");
    std::string data;
    switch (format) {
    case MeshFormat::Ply: data = encode_ply(mesh, options); break;
    case MeshFormat::Obj: data = encode_obj(mesh, options); break;
    case MeshFormat::Off: data = encode_off(mesh); break;
    }
    write_file_atomically(path, data);  // output_file.h: temporary + checked writes + rename
}

Mesh read_mesh(const std::string& path)
{
    MeshFormat format;
    try {
        format = mesh_format_from_path(path);
    } catch (const OptionError& e) {
        throw InputError(e.what());
    }
    const std::string data = slurp(path);
    switch (format) {
    case MeshFormat::Ply: return read_ply(path, data);
    case MeshFormat::Obj: return read_obj(path, data);
    case MeshFormat::Off: return read_off(path, data);
    }
    return Mesh();
}

std::vector<Vec3> vertex_normals(const Mesh& mesh)
{
    std::vector<Vec3> n(mesh.points.size(), Vec3(0.0));
    for (const Tri& t : mesh.triangles) {
        const Vec3& a = mesh.points[t[0]];
        const Vec3 c = (mesh.points[t[1]] - a).cross(mesh.points[t[2]] - a); // |c| = 2 * area
        for (int v : t) n[v] += c;
    }
    for (Vec3& v : n) {
        const double len = v.length();
        if (len > 0) v /= len;
    }
    return n;
}

} // namespace vdb_isofit
