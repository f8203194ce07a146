#pragma once
/// @file mesh.h
/// The triangle mesh type of vdb_isofit, made for TBB per-vertex work: flat arrays of positions and
/// triangles, and an adjacency (one-rings in CSR form) that is cheap to rebuild after a topology change.
///
/// Conventions (fixed once, for every stage):
/// - positions are in world units (double precision);
/// - triangles are wound counter-clockwise seen from outside the material, so that normals point out of
///   the material and the enclosed volume of a closed mesh is positive;
/// - a valid mesh is closed, 2-manifold (every edge in exactly two triangles, every vertex link a single
///   cycle) and consistently oriented (each interior edge used once in each direction).

#include <openvdb/math/Vec3.h>

#include <array>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

namespace vdb_isofit {

using Vec3 = openvdb::math::Vec3d;
using Tri = std::array<int, 3>;

/// A triangle mesh: positions, triangles, and optional per-vertex attributes.
struct Mesh
{
    std::vector<Vec3> points;      ///< vertex positions, world units
    std::vector<Tri> triangles;    ///< vertex indices, counter-clockwise seen from outside
    /// Refinement level at which each vertex was created (0 = base mesh vertex); empty when unknown.
    std::vector<int> vertexLevel;

    size_t vertexCount() const { return points.size(); }
    size_t triangleCount() const { return triangles.size(); }
};

/// Vertex adjacency in CSR form. Built from a closed manifold mesh; the one-ring of a vertex is ordered
/// counter-clockwise (seen from outside) and ringFaces[k] is the triangle (v, ring[k], ring[k+1]).
/// Cost: O(triangles), one sort. Rebuild after every topology change.
struct Adjacency
{
    std::vector<int> offset;     ///< size vertexCount()+1; ring of v is ring[offset[v] .. offset[v+1])
    std::vector<int> ring;       ///< neighbour vertices, counter-clockwise
    std::vector<int> ringFaces;  ///< ringFaces[k]: the triangle between ring[k] and ring[k+1 (cyclic)]

    int valence(int v) const { return offset[v + 1] - offset[v]; }

    /// Build from a closed, manifold, oriented mesh. Throws InternalError if the mesh is not one
    /// (use validate() for a report instead of an exception).
    static Adjacency build(const Mesh& mesh);
    /// The rings of the listed vertices only (the same rings, in the same order, as build()); every other
    /// vertex gets an empty ring. For work on a small part of a big mesh: cost O(triangles) of a light scan
    /// plus O(listed vertices). Throws InternalError if a listed vertex's link is not one oriented cycle.
    static Adjacency build(const Mesh& mesh, const std::vector<int>& vertices);
};

/// What validate() found. ok() when the mesh is closed, manifold, oriented and has no degenerate or
/// folded triangles.
struct ValidationReport
{
    bool closed = true;            ///< every edge has two triangles
    bool manifold = true;          ///< no edge in more than two triangles, every vertex link one cycle
    bool oriented = true;          ///< every edge used once in each direction
    size_t unreferencedVertices = 0;
    size_t degenerateTriangles = 0;  ///< zero area (below areaTolerance) or repeated vertex
    size_t foldedEdges = 0;          ///< edges whose two triangles' normals make an angle above foldAngle
    std::string message;             ///< first problem found, human-readable; empty when ok()

    bool ok() const
    {
        return closed && manifold && oriented && unreferencedVertices == 0 &&
               degenerateTriangles == 0 && foldedEdges == 0;
    }
};

struct ValidateOptions
{
    double areaTolerance = 1e-12;  ///< world units squared; a triangle with smaller area is degenerate (>= 0)
    double foldAngleDegrees = 170.0; ///< dihedral normal angle above which an edge is folded (0..180]
    bool checkGeometry = true;     ///< also count degenerate and folded triangles (costs O(triangles))
};

/// Check the mesh invariants. Cost O(triangles log triangles). Never throws.
ValidationReport validate(const Mesh& mesh, const ValidateOptions& options = {});

/// Throw InternalError with `where` and the report's message when validate() fails. Called after every
/// mutation in debug checks (and always in the tests).
void require_valid(const Mesh& mesh, const char* where, const ValidateOptions& options = {});

/// Topology of a closed mesh: connected components and Euler characteristic V - E + F;
/// genus = (2 * components - euler) / 2 when the mesh is closed and orientable.
struct MeshTopology
{
    int components = 0;
    int euler = 0;
    int genus = 0;
    std::vector<int> componentOfTriangle; ///< component index of every triangle
};
MeshTopology mesh_topology(const Mesh& mesh);

/// Remove the connected components (mesh_topology()'s) whose bounding box is shorter than `maxExtent`
/// (world units) on every axis, except the largest one (most triangles, the lowest index among equal
/// ones), with their vertices; the kept vertices and triangles keep their order (indices compacted,
/// vertexLevel too). Returns how many components were removed. Cost O(vertices + triangles log).
size_t remove_small_components(Mesh& mesh, double maxExtent);

/// Signed enclosed volume (positive for outward-wound closed meshes), world units cubed.
double enclosed_volume(const Mesh& mesh);

/// Total surface area, world units squared.
double surface_area(const Mesh& mesh);

/// Area-weighted unit normal of triangle t (zero vector for a degenerate triangle).
Vec3 triangle_normal(const Mesh& mesh, int t);

/// Shape statistics of a mesh, for the benchmark, the --stats output and the tests (paper section 4.2
/// aims at a regular parameterization: valence 6, no sliver triangles).
struct MeshStats
{
    size_t vertices = 0;             ///< vertices used by at least one triangle
    size_t triangles = 0;
    size_t edges = 0;                ///< distinct undirected edges
    double minAngleMeanDegrees = 0;  ///< mean over triangles of the triangle's smallest angle, degrees
    double minAngleMinDegrees = 0;   ///< smallest angle in the mesh, degrees
    double shareMinAngleBelow10 = 0; ///< fraction of triangles whose smallest angle is below 10 degrees
    double shareMinAngleBelow20 = 0; ///< ... below 20 degrees
    double shareMinAngleBelow30 = 0; ///< ... below 30 degrees
    std::vector<size_t> valenceHistogram; ///< valenceHistogram[k]: used vertices with k distinct neighbours
    double shareValence6 = 0;        ///< fraction of used vertices with valence 6
    double edgeLengthMin = 0;        ///< world units
    double edgeLengthMax = 0;        ///< world units
    double edgeLengthMean = 0;       ///< world units
    double edgeLengthStddev = 0;     ///< world units (population standard deviation)
};

/// Compute MeshStats. Works on any mesh (no manifoldness needed; degenerate triangles count as angle 0).
/// Cost O(triangles), serial.
MeshStats mesh_stats(const Mesh& mesh);

/// Undo the moves that turned a triangle over: every triangle whose normal now points against its normal
/// with the positions `before` gets its three vertices back to `before`, repeated until none is left.
/// Returns the vertices restored. The test is parallel, the restoring serial in triangle order:
/// deterministic. Cost O(triangles).
/// `mayTurn` (optional, one entry per triangle): triangles with a nonzero entry are exempt (the caller knows
/// they faced the wrong way before, e.g. against the surface's outward normal, so turning them is a repair).
/// `restored` (optional): appended (vertex, the position it was sent back from) for every vertex restored, in
/// the order restored (each vertex at most once).
size_t undo_flips(const Mesh& mesh, std::vector<Vec3>& points, const std::vector<Vec3>& before,
                  const std::vector<unsigned char>* mayTurn = nullptr,
                  std::vector<std::pair<int, Vec3>>* restored = nullptr);

/// Undo the moves that folded an edge: every edge whose two triangles' normals are now more than
/// foldAngleDegrees apart, and were not with the positions `before`, gets the four vertices of its two
/// triangles back to `before`, repeated until none is left (an edge folded before may stay so: this keeps
/// moves from making folds, the fold repair of unfold.h takes out old ones). Returns the vertices restored.
/// `adj` must be the full adjacency of `mesh`. The test is parallel, the restoring serial in vertex order:
/// deterministic. Cost O(edges) per repetition.
size_t undo_folds(const Mesh& mesh, const Adjacency& adj, std::vector<Vec3>& points, const std::vector<Vec3>& before,
                  double foldAngleDegrees);

} // namespace vdb_isofit
