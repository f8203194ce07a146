// mc_reference: the benchmark's reference mesher — OpenVDB's own marching cubes on a .vdb.
//
//   mc_reference INPUT.vdb OUTPUT.{ply,obj,off} [--grid NAME] [--iso V] [--adaptivity A]
//                [--stats FILE.json] [--quiet]
//
// Adaptivity 0 (default): full-resolution marching cubes (openvdb::tools::volumeToMesh), every quad split
// into two triangles along its shorter diagonal. --adaptivity A in (0, 1]: OpenVDB's adaptive mesher, the
// competitor at a given triangle count. Triangles are wound so that normals point out of the material
// (positive enclosed volume), the project's convention; volumeToMesh's winding is flipped when needed.
// Iso-value: --iso, else the grid's float metadata "iso_value", else 0 for a level set; a fog grid without
// either is an error. The grid is read without delayed loading, so "load" seconds include the voxels.
// --dense FILE.raw (instead of the output mesh): write the grid's values over its active bounding box padded by
// one voxel (the background value there, so that a surface touching the box closes as volumeToMesh closes it),
// float32 little-endian, x fastest, and FILE.raw.json with dims, origin (world position of the first value),
// spacing and iso: the input of the primal marching-cubes reference (bench/primal_mc.py, VTK's flying edges).
// FILE.raw.json also has "axes": the world step of one index step along x, y and z (the transform's linear
// part, so oblique and sheared grids work). Refused for grids whose transform is not linear (frustum).
// Exit status 0; 2 usage; 1 other errors (one line on stderr).
#include "cli_args.h"

#include "vdb_isofit/mesh.h"
#include "vdb_isofit/mesh_io.h"

#include <openvdb/openvdb.h>
#include <openvdb/tools/VolumeToMesh.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <cstdio>
#include <vector>

namespace {

const char* kUsage =
    "usage: mc_reference INPUT.vdb OUTPUT.{ply,obj,off} [--grid NAME] [--iso V] [--adaptivity A]\n"
    "                    [--stats FILE.json] [--quiet]\n"
    "       mc_reference INPUT.vdb --dense FILE.raw [--grid NAME] [--iso V]\n"
    "  --adaptivity A  0 (default) = full-resolution marching cubes; (0,1] = OpenVDB's adaptive mesher\n"
    "  --iso V         default: the grid's 'iso_value' metadata, or 0 for a level set\n"
    "  --stats FILE    JSON with seconds (load, mesh, write), vertices, triangles, iso, adaptivity\n"
    "  --dense FILE    write the padded dense block of values (float32) and FILE.json, no mesh\n";

using vdb_isofit::cli::UsageError;

/// The dense block for the primal reference (see the file comment).
template <typename GridT>
void write_dense(const GridT& grid, double iso, const std::string& path)
{
    const openvdb::math::Transform& xf = grid.transform();
    // A linear map (scale, rotation, shear, translation) is written as the world step of one index step
    // along each axis; primal_mc.py meshes in index space and maps the points through it, so oblique scans
    // (a NIfTI sform kept in the transform) get a primal reference too. A frustum map is not linear.
    if (!xf.isLinear()) throw std::runtime_error("--dense needs a linear (affine) transform");
    const openvdb::Vec3d sp = grid.voxelSize();
    openvdb::CoordBBox box = grid.evalActiveVoxelBoundingBox();
    if (box.empty()) throw std::runtime_error("--dense: the grid has no active voxels");
    box.expand(1);
    const openvdb::Coord dim = box.dim();
    auto acc = grid.getConstAccessor();
    const std::string tmp = path + ".part";
    {
        std::ofstream out(tmp, std::ios::binary);
        std::vector<float> row(size_t(dim.x()));
        for (int k = box.min().z(); k <= box.max().z(); ++k)
            for (int j = box.min().y(); j <= box.max().y(); ++j) {
                for (int i = box.min().x(); i <= box.max().x(); ++i)
                    row[size_t(i - box.min().x())] = float(acc.getValue(openvdb::Coord(i, j, k)));
                out.write(reinterpret_cast<const char*>(row.data()), std::streamsize(row.size() * sizeof(float)));
            }
        if (!out) throw std::runtime_error("cannot write '" + path + "'");
    }
    std::rename(tmp.c_str(), path.c_str());
    const openvdb::Vec3d origin = xf.indexToWorld(box.min());
    std::ofstream js(path + ".json");
    js.precision(17);
    js << "{\"dims\": [" << dim.x() << ", " << dim.y() << ", " << dim.z() << "], \"origin\": [" << origin[0]
       << ", " << origin[1] << ", " << origin[2] << "], \"spacing\": [" << sp[0] << ", " << sp[1] << ", " << sp[2]
       << "], \"axes\": [";
    for (int a = 0; a < 3; ++a) {
        openvdb::Vec3d e = box.min().asVec3d();
        e[a] += 1.0;
        const openvdb::Vec3d d = xf.indexToWorld(e) - origin;
        js << (a ? ", " : "") << "[" << d[0] << ", " << d[1] << ", " << d[2] << "]";
    }
    js << "], \"iso\": " << iso << ", \"level_set\": "
       << (grid.getGridClass() == openvdb::GRID_LEVEL_SET ? "true" : "false") << "}\n";
    if (!js) throw std::runtime_error("cannot write '" + path + ".json'");
}

double seconds_since(std::chrono::steady_clock::time_point t0)
{
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

} // namespace

int main(int argc, char* argv[])
{
    std::string input, output, gridName, statsPath, densePath;
    double iso = 0.0, adaptivity = 0.0;
    bool haveIso = false, quiet = false;
    try {
        vdb_isofit::cli::Args a(argc, argv);
        while (a.next()) {
            if (a.is("-h", "--help")) {
                std::cout << kUsage;
                return 0;
            } else if (a.is("--grid")) gridName = a.value();
            else if (a.is("--iso")) { iso = a.number(); haveIso = true; }
            else if (a.is("--adaptivity")) {
                adaptivity = a.number();
                if (adaptivity < 0 || adaptivity > 1) throw UsageError("--adaptivity needs a value in [0, 1]");
            } else if (a.is("--stats")) statsPath = a.value();
            else if (a.is("--dense")) densePath = a.value();
            else if (a.is("--quiet", "-q")) quiet = true;
            else a.positional({&input, &output});
        }
        if (input.empty() || (output.empty() == densePath.empty()))
            throw UsageError("need INPUT.vdb and either an OUTPUT mesh or --dense FILE.raw");
    } catch (const UsageError& e) {
        std::cerr << "mc_reference: " << e.what() << "\n" << kUsage;
        return 2;
    }

    try {
        openvdb::initialize();
        const auto t0 = std::chrono::steady_clock::now();
        openvdb::GridBase::Ptr base;
        {
            openvdb::io::File file(input);
            try {
                file.open(/*delayLoad=*/false);
            } catch (const std::exception& e) {
                throw std::runtime_error("cannot read '" + input + "' as a .vdb (" + e.what() + ")");
            }
            if (gridName.empty()) {
                for (auto it = file.beginName(); it != file.endName(); ++it) {
                    auto meta = file.readGridMetadata(it.gridName());
                    if (meta->isType<openvdb::FloatGrid>() || meta->isType<openvdb::DoubleGrid>()) {
                        gridName = it.gridName();
                        break;
                    }
                }
                if (gridName.empty()) throw std::runtime_error("'" + input + "' holds no float or double grid");
            }
            if (!file.hasGrid(gridName)) throw std::runtime_error("'" + input + "' has no grid named '" + gridName + "'");
            base = file.readGrid(gridName);
            file.close();
        }
        const bool levelSet = base->getGridClass() == openvdb::GRID_LEVEL_SET;
        if (!haveIso) {
            if (auto m = base->getMetadata<openvdb::FloatMetadata>("iso_value")) iso = m->value();
            else if (auto d = base->getMetadata<openvdb::DoubleMetadata>("iso_value")) iso = d->value();
            else if (levelSet) iso = 0.0;
            else throw std::runtime_error("grid '" + gridName + "' has no iso_value metadata; give --iso V");
        }
        const double loadSeconds = seconds_since(t0);
        if (!densePath.empty()) {
            if (auto fg = openvdb::GridBase::grid<openvdb::FloatGrid>(base)) write_dense(*fg, iso, densePath);
            else if (auto dg = openvdb::GridBase::grid<openvdb::DoubleGrid>(base)) write_dense(*dg, iso, densePath);
            else throw std::runtime_error("grid '" + gridName + "' is not a float or double grid");
            return 0;
        }

        const auto t1 = std::chrono::steady_clock::now();
        std::vector<openvdb::Vec3s> points;
        std::vector<openvdb::Vec3I> tris;
        std::vector<openvdb::Vec4I> quads;
        double voxelSize = 0.0;
        if (auto fg = openvdb::GridBase::grid<openvdb::FloatGrid>(base)) {
            openvdb::tools::volumeToMesh(*fg, points, tris, quads, iso, adaptivity, true);
            { const auto v = fg->voxelSize(); voxelSize = std::min({v[0], v[1], v[2]}); }
        } else if (auto dg = openvdb::GridBase::grid<openvdb::DoubleGrid>(base)) {
            openvdb::tools::volumeToMesh(*dg, points, tris, quads, iso, adaptivity, true);
            { const auto v = dg->voxelSize(); voxelSize = std::min({v[0], v[1], v[2]}); }
        } else {
            throw std::runtime_error("grid '" + gridName + "' is not a float or double grid");
        }
        vdb_isofit::Mesh mesh;
        mesh.points.reserve(points.size());
        for (const auto& p : points) mesh.points.emplace_back(p[0], p[1], p[2]);
        mesh.triangles.reserve(tris.size() + 2 * quads.size());
        for (const auto& t : tris) mesh.triangles.push_back({int(t[0]), int(t[1]), int(t[2])});
        for (const auto& q : quads) {
            const auto& P = mesh.points;
            // Shorter diagonal: the two triangles are closer to equilateral.
            if ((P[q[0]] - P[q[2]]).lengthSqr() <= (P[q[1]] - P[q[3]]).lengthSqr()) {
                mesh.triangles.push_back({int(q[0]), int(q[1]), int(q[2])});
                mesh.triangles.push_back({int(q[0]), int(q[2]), int(q[3])});
            } else {
                mesh.triangles.push_back({int(q[0]), int(q[1]), int(q[3])});
                mesh.triangles.push_back({int(q[1]), int(q[2]), int(q[3])});
            }
        }
        // Orientation: make the enclosed volume positive (normals out of the material).
        bool flipped = false;
        if (vdb_isofit::enclosed_volume(mesh) < 0.0) {
            for (auto& t : mesh.triangles) std::swap(t[1], t[2]);
            flipped = true;
        }
        const double meshSeconds = seconds_since(t1);

        const auto t2 = std::chrono::steady_clock::now();
        vdb_isofit::write_mesh(output, mesh);
        const double writeSeconds = seconds_since(t2);

        if (!statsPath.empty()) {
            std::ostringstream js;
            js.precision(9);
            js << "{\n  \"tool\": \"mc_reference\",\n  \"input\": \"" << input << "\",\n  \"grid\": \"" << gridName
               << "\",\n  \"iso\": " << iso << ",\n  \"adaptivity\": " << adaptivity
               << ",\n  \"voxel_size\": " << voxelSize << ",\n  \"vertices\": " << mesh.points.size()
               << ",\n  \"triangles\": " << mesh.triangles.size() << ",\n  \"mc_triangles\": " << tris.size()
               << ",\n  \"mc_quads\": " << quads.size() << ",\n  \"winding_flipped\": " << (flipped ? "true" : "false")
               << ",\n  \"seconds\": {\"load\": " << loadSeconds << ", \"mesh\": " << meshSeconds
               << ", \"write\": " << writeSeconds << ", \"total\": " << seconds_since(t0) << "}\n}\n";
            std::ofstream out(statsPath);
            out << js.str();
            if (!out) throw std::runtime_error("cannot write stats '" + statsPath + "'");
        }
        if (!quiet)
            std::cerr << "mc_reference: " << input << " grid '" << gridName << "' iso " << iso << " adaptivity "
                      << adaptivity << ": " << mesh.points.size() << " vertices, " << mesh.triangles.size()
                      << " triangles; load " << loadSeconds << " s, mesh " << meshSeconds << " s, write "
                      << writeSeconds << " s -> " << output << "\n";
        return 0;
    } catch (const std::exception& e) {
        std::cerr << "mc_reference: " << e.what() << "\n";
        return 1;
    }
}
