#pragma once
/// @file relax.h
/// Tangential relaxation of the mesh vertices (paper section 4.2).
///
/// One step moves every vertex by lambda * T(v), where T is the tangential part of the uniform Laplacian,
///   L(v) = 1/|N_v| sum_{w in N_v} (w - v),   T(v) = L(v) - <L(v)|n_v> n_v     (eqs. 5, 6),
/// n_v the vertex normal of project.h. The tangential part spreads the vertices evenly without the shrinking
/// of the plain Laplacian (after Wood et al., ref. [30]); the projection that follows puts them back on S^l.
///
/// Parallel over vertices; new positions go to a second buffer that replaces the old one after each step,
/// so the result is the same for any thread count. Cost O(triangles) per step.

#include "vdb_isofit/mesh.h"
#include "vdb_isofit/project.h"

#include <cstddef>
#include <vector>

namespace vdb_isofit {

struct RelaxOptions
{
    double damping = 0.5;   ///< lambda: fraction of T(v) applied per step, (0, 1]
    int iterations = 1;     ///< relaxation steps per call, >= 1 (normals recomputed every step)
    NormalOptions normals;  ///< how n_v is computed (as in projection)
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
