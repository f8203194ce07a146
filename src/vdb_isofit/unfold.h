#pragma once
/// @file unfold.h
/// Repair of folded edges left on S^0 after the final projection (issue 11's soak: every output without
/// folded edges).
///
/// A folded edge is one whose two triangles' normals make an angle above a threshold: the mesh doubles back
/// on itself there. Measured where the fit leaves them (random blobs, noisy shapes, plates with holes; the
/// soak's 1000 volumes): at concave creases where two sheets of S^0 meet at a sharp angle (the union of
/// blobs), a vertex of one sheet and a vertex of the other end up on the same side of their shared edge;
/// all vertices are on S^0 and the projection and relaxation (whose normals are the mesh's own, wrong in a
/// pleat) do not undo it.
///
/// The repair moves vertices only (the semi-regular connectivity is kept; flip_folds() below changes the
/// connectivity, for meshes that are their own base): every vertex of a folded edge's
/// two triangles is tried at the centroid of its one-ring (the uniform Laplacian, which opens a pleat), at
/// four points on the way to it, where it is, at the midpoint of each spoke and at the centroid of each star
/// triangle, each walked onto S^0 (LevelField::Sampler::surfaceFoot, within footRadiusVoxels), and the best
/// move is kept only when the star's folded edges get fewer or its largest fold angle goes down and no
/// triangle of its star degenerates or becomes a sliver (UnfoldOptions::minAngleDegrees). Passes repeat while folds remain and a pass changed something. Serial
/// in vertex order (folds are few): deterministic. Cost O(triangles) per pass to find the folds, plus
/// O(folds x valence^2) for the candidates.
/// Measured on the soak's 1000 volumes: with the ring-centroid candidates only (1, 0.5, 0 of the way) 990
/// valid, 9 with a folded edge left; with the spoke midpoints and star centroids too, 994 (the 6 left are
/// above 1 voxel of error; 2 of them, anisotropic, 708 and 857, also keep a folded edge in world space,
/// which they did not without the sliver guard: 0.2 degrees kept 857 fold-free, but no value kept both).

#include "vdb_isofit/coverage.h"
#include "vdb_isofit/field.h"
#include "vdb_isofit/mesh.h"

#include <cstddef>
#include <vector>

namespace vdb_isofit {

struct UnfoldOptions
{
    /// An edge is folded when its triangles' normals make an angle above this, degrees, (90, 180]. Well
    /// below validate()'s 170 because an anisotropic input is fitted in its cubic index space and mapped to
    /// its world afterwards, which opens angles: soak seed 57 (spacing 1 x 1.7 x 1.5) kept a fold in world
    /// space with 150 here, none with 120. Smooth surfaces have no edge near this at the voxel scale.
    double foldAngleDegrees = 120.0;
    int maxPasses = 20;             ///< passes over the folded edges, >= 0 (0 = off)
    double footRadiusVoxels = 1.5;  ///< the moved vertex must reach S^0 within this, voxels of level 0, > 0
    /// a move may not take its star's smallest angle below the smaller of this and what it was, degrees,
    /// [0, 60) (no slivers: validate() calls a near-zero-area triangle degenerate)
    double minAngleDegrees = 2.0;
    /// passes of edge flips over the folds the vertex moves leave, >= 0 (0 = off); flip_folds(), used by
    /// the fit on an unrefined single-level mesh only (a flip would break the subdivision connectivity)
    int flipPasses = 4;
    /// a flip may not put a face sample of its two new triangles farther than this from S^0 (first order,
    /// voxels of level 0), > 0
    double flipMaxErrorVoxels = 0.5;
};

struct UnfoldStats
{
    size_t foldedBefore = 0; ///< folded edges (UnfoldOptions::foldAngleDegrees) before the repair
    size_t foldedAfter = 0;  ///< ... after it
    size_t moves = 0;        ///< vertex moves kept
    int passes = 0;          ///< passes done
};

/// Repair folded edges of the closed mesh `mesh` with positions `points` (which may be mesh.points or
/// Hierarchy::points()) against S^0 of `field` (see the file comment). Vertices move only onto S^0.
/// Precondition: closed manifold oriented mesh. Throws OptionError on bad options.
/// `guard` (optional, coverage.h): a move must also keep the crossings of S^0 its star covered (on the MRI
/// brain the repair moves ~2000 stars; unguarded they bridged narrow gaps the relaxation was kept from).
UnfoldStats unfold(const Mesh& mesh, std::vector<Vec3>& points, const LevelField& field,
                   const UnfoldOptions& options = {}, const CoverageGuard* guard = nullptr);

struct FoldFlipStats
{
    size_t foldedBefore = 0; ///< folded edges (UnfoldOptions::foldAngleDegrees) before the flips
    size_t foldedAfter = 0;  ///< ... after them
    size_t flips = 0;        ///< edges flipped
    int passes = 0;          ///< passes done
};

/// Flip the folded edges that vertex moves did not open (unfold() keeps connectivity; measured on the
/// scans' single-level outputs: 1-11 folded edges left after it, where no candidate position on S^0
/// lowered its star's folds). The edge (a, b) of triangles (a, b, c) and
/// (b, a, d) becomes (c, d) when that lowers the folded edges among the five it changes (the edge and the
/// quad's four sides; then the worst angle), no new triangle is degenerate, a sliver (minAngleDegrees),
/// turned against grad phi or farther than flipMaxErrorVoxels from S^0, and a and b keep valence >= 4.
/// No coverage guard (CoverageGuard): on the MRI brain it refused the one flip its output needed, whose
/// two-sided error stayed 0.9998 voxels; the caller measures the output. Changes mesh.triangles only
/// (vertex indices and positions are kept); a pass goes over the folded edges in ascending order, serially:
/// deterministic. Precondition: closed manifold oriented mesh (kept). Throws OptionError on bad options.
/// Cost O(triangles x valence) per pass to find the folds, plus O(folds) edits.
FoldFlipStats flip_folds(Mesh& mesh, const LevelField& field, const UnfoldOptions& options = {});

/// Triangles (positions `points`) whose normal points against grad phi of `field` at their centroid:
/// turned over with respect to the surface (a pleat of the mesh lying on S^l). Callers of undo_flips()
/// exempt them (its `mayTurn`), so that a move turning them back the right way is kept (undoing it would
/// lock the pleat in). One entry per triangle. Parallel, deterministic. Cost O(triangles) gradient samples.
std::vector<unsigned char> triangles_against_surface(const Mesh& mesh, const std::vector<Vec3>& points,
                                                     const LevelField& field);

/// Edges of `mesh` (positions `points`) whose triangles' normals make an angle above foldAngleDegrees.
size_t count_folded_edges(const Mesh& mesh, const Adjacency& adj, const std::vector<Vec3>& points,
                          double foldAngleDegrees);

namespace detail {
/// Folded edges and the worst fold of the edges whose dihedral depends on v's position (its spokes and its
/// link edges), shared by unfold() and restore_coverage() (coverage.h) to accept a move of v.
struct StarScore
{
    int folded = 0;      ///< edges whose normals' cosine is below cosFold
    double worst = 1.0;  ///< the smallest cosine
    bool better_than(const StarScore& o) const
    {
        return folded < o.folded || (folded == o.folded && worst > o.worst + 1e-12);
    }
};
/// `adj` must hold the rings of v and of its neighbours (link edges read theirs).
StarScore star_score(const Mesh& mesh, const Adjacency& adj, const std::vector<Vec3>& P, int v, double cosFold);
/// True when a triangle around v has twice-area squared at most minArea2 (world units^4).
bool star_degenerate(const Mesh& mesh, const Adjacency& adj, const std::vector<Vec3>& P, int v, double minArea2);
/// Smallest angle of the triangles around v, degrees (0 for a degenerate one).
double star_min_angle(const Mesh& mesh, const Adjacency& adj, const std::vector<Vec3>& P, int v);
/// True when v's star's smallest angle fell below the smaller of oldMin and minAngle (degrees): a sliver.
bool star_sliver(const Mesh& mesh, const Adjacency& adj, const std::vector<Vec3>& P, int v, double oldMin,
                 double minAngle);
} // namespace detail

} // namespace vdb_isofit
