#pragma once
/// @file mesh_io.h
/// Mesh files: write the output mesh as PLY (binary little-endian by default, or ASCII), OBJ or OFF, and
/// read PLY/OBJ/OFF back (the tests, the benchmark's compare tool and --base-mesh round trips use it).
///
/// Writing goes to a temporary file in the destination directory that is renamed over the destination
/// only after every byte was written and the file closed, so a failed write never leaves a partial file.

#include "vdb_isofit/mesh.h"

#include <string>
#include <vector>

namespace vdb_isofit {

/// File formats, chosen from the file name's extension (case-insensitive).
enum class MeshFormat { Ply, Obj, Off };

/// The format for `path` from its extension (.ply, .obj, .off). Throws OptionError naming the supported
/// extensions when the extension is none of them.
MeshFormat mesh_format_from_path(const std::string& path);

struct WriteMeshOptions
{
    bool ascii = false;        ///< PLY only: ASCII instead of binary little-endian
    bool normals = false;      ///< PLY only: per-vertex float nx ny nz (area-weighted unit vertex normals)
    bool level = true;         ///< PLY only: per-vertex int "level" property when mesh.vertexLevel is set
    std::vector<std::string> comments; ///< PLY "comment" / OBJ "#" lines (e.g. the world frame); one line
                                       ///< each, newlines replaced by spaces; OFF files get none
};

/// Write `mesh` to `path` in the format of its extension. PLY: float x y z [nx ny nz] [int level], faces
/// as "list uchar int vertex_indices". OBJ/OFF: positions with 12 significant digits, no attributes.
/// Throws OptionError for an unknown extension, OutputError (with the path and the reason) when the file
/// cannot be written. Cost O(vertices + triangles).
void write_mesh(const std::string& path, const Mesh& mesh, const WriteMeshOptions& options = {});

/// Read a mesh from a PLY (ASCII, binary little- or big-endian; any scalar type for x y z; list faces with
/// any integer count and index type; an int/uint/short/uchar/float "level" vertex property is read into
/// vertexLevel), OBJ (v and f records; f indices may be negative and carry /vt/vn parts) or OFF file.
/// Polygons are triangulated as fans. Throws InputError naming the file and the problem.
Mesh read_mesh(const std::string& path);

/// Area-weighted unit vertex normals (zero for an isolated vertex). Cost O(triangles).
std::vector<Vec3> vertex_normals(const Mesh& mesh);

} // namespace vdb_isofit
