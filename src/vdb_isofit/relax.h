#pragma once
/// @file relax.h
/// Tangential relaxation of the mesh vertices (paper section 4.2).
///
/// One step moves every vertex by lambda * T(v), where T is the tangential part of the uniform Laplacian,
///   L(v) = 1/|N_v| sum_{w in N_v} (w - v),   T(v) = L(v) - <L(v)|n_v> n_v     (eqs. 5, 6),
/// n_v the vertex normal of project.h. The tangential part spreads the vertices evenly without the shrinking
/// of the plain Laplacian (after Wood et al., ref. [30]); the projection that follows puts them back on S^l.
/// Optional shape steps after them (RelaxOptions::shapeSteps) optimize the stars' mean ratio instead, the
/// element quality of mesh optimization (Knupp, "Algebraic mesh quality metrics", SIAM J. Sci. Comput. 23,
/// 2001; as in Mesquite's shape improvement), one vertex at a time against its old ring (Jacobi).
///
/// Parallel over vertices; new positions go to a second buffer that replaces the old one after each step,
/// so the result is the same for any thread count. Cost O(triangles) per step (a shape step evaluates each
/// star up to 9 times).

#include "vdb_isofit/mesh.h"
#include "vdb_isofit/project.h"

#include <cstddef>
#include <vector>

namespace vdb_isofit {

struct RelaxOptions
{
    double damping = 0.5;   ///< lambda: fraction of T(v) applied per step, (0, 1]
    int iterations = 1;     ///< eq. 6 steps per call, >= 1 (normals recomputed every step)
    NormalOptions normals;  ///< how n_v is computed (as in projection)
    /// Shape steps after the eq. 6 steps, >= 0: each moves every vertex in its tangent plane down the
    /// gradient of sum_T 1/q(T) over its star, q = 4 sqrt(3) area / (sum of squared edge lengths) the mean
    /// ratio (1 for an equilateral triangle, -> 0 when degenerate), by a backtracking line search from
    /// damping x the mean ring edge length (a move that does not lower the sum by the Armijo rule is not
    /// made). The uniform Laplacian spreads vertices but leaves a red-green mesh's closure triangles near
    /// 30 degrees (a bisected equilateral triangle is 30-60-90); this is what evens them out.
    int shapeSteps = 0;
    /// A shape step leaves a vertex where it is when a triangle of its star turns from the vertex normal by
    /// more than this, degrees, (0, 180] (180: never): at a crease the tangent plane is no guide to the
    /// surface, and a move along it can leave the vertex where the projection finds no sheet.
    double shapeMaxTurnDegrees = 180.0;
};

struct RelaxStats
{
    int iterations = 0;            ///< steps done
    double meanDisplacement = 0.0; ///< mean |move| over all vertices in the last step, world units
    double maxDisplacement = 0.0;  ///< largest |move| in the last step, world units
};

/// Relax all vertices of `mesh` (positions read from and written to `points`, which may be mesh.points or
/// Hierarchy::points()). `fixed` (optional, size vertexCount): vertices with a nonzero entry do not move
/// (and cost nothing: adj needs only the rings of the others, see Adjacency::build(mesh, vertices)).
/// Precondition: closed manifold mesh, adj built from it. Throws OptionError on bad options.
RelaxStats relax(const Mesh& mesh, const Adjacency& adj, std::vector<Vec3>& points,
                 const RelaxOptions& options = {}, const std::vector<unsigned char>* fixed = nullptr);

/// Convenience: relax `mesh` in place (builds the adjacency).
RelaxStats relax(Mesh& mesh, const RelaxOptions& options = {});

} // namespace vdb_isofit
