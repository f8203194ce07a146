#pragma once
/// @file decimate.h
/// Base mesh clean-up after marching cubes (paper section 3, Fig. 5) and, beyond the paper, a base mesh
/// improvement (edge flips towards valence 6, tangential smoothing with a pull back onto the coarse
/// iso-surface, optional split/collapse towards a target edge length).
///
/// decimate(): the paper's two-pass short-edge removal with threshold alpha * 2^L h:
///   pass 1: every triangle whose three edges are all short is replaced by one vertex at its barycentre;
///   pass 2: the remaining short edges collapse to their midpoints, shortest first.
/// A collapse that would break the closed oriented 2-manifold (link condition, valence < 3, duplicate
/// triangles), create a degenerate triangle, or turn a triangle's normal by more than
/// maxNormalChangeDegrees is skipped (rolled back) and counted. The order is fixed (sorted by length, ties
/// by vertex index), so the result does not depend on the thread count (the stage is serial: base meshes
/// are small, O(triangles log triangles)).
///
/// Measured (level sets at h = 1, 16^3..32^3 voxels, alpha 0.5): sphere 1.6-6.1%, torus 1.5-6.0%, thin
/// shell 2.1-4.3% fewer triangles -- well below the paper's ~20%, because OpenVDB's mesher places one
/// vertex per voxel (dual, not edge-crossing vertices), so tiny corner-cut triangles are rare.
///
/// Every stage here takes and returns a closed, manifold, consistently oriented mesh (see mesh.h).

#include "vdb_isofit/mesh.h"

#include <openvdb/openvdb.h>

#include <cstddef>
#include <utility>
#include <vector>

namespace vdb_isofit {

/// Options of decimate(). Lengths are in voxels of the level the base mesh came from (voxelSize).
struct DecimateOptions
{
    double alpha = 0.5;                  ///< short-edge threshold in voxels of that level (paper: 0.5); > 0
    double voxelSize = 1.0;              ///< 2^L h, world units, of the level the base mesh came from; > 0
    double maxNormalChangeDegrees = 60.0; ///< a collapse may turn a triangle's normal by at most this (0..180)
    double minAreaVoxels2 = 1e-8;        ///< triangles below this area (voxels^2 of that level) are degenerate
};

struct DecimateStats
{
    size_t trianglesBefore = 0;
    size_t trianglesAfter = 0;
    size_t verticesBefore = 0;
    size_t verticesAfter = 0;
    size_t pass1Collapses = 0;   ///< triangles replaced by their barycentre
    size_t pass2Collapses = 0;   ///< edges collapsed to their midpoint
    size_t pass1Skipped = 0;     ///< short triangles kept because removing them would break the mesh
    size_t pass2Skipped = 0;     ///< short edges kept for the same reason
    double seconds = 0.0;
};

/// Two-pass short-edge decimation (paper section 3). Precondition: `mesh` is closed, manifold, oriented
/// (throws InternalError otherwise); OptionError for options out of range. Keeps vertexLevel (all 0).
DecimateStats decimate(Mesh& mesh, const DecimateOptions& options = {});

/// Options of improve_base_mesh(). Lengths in voxels of the level of `phi` (its voxel size).
struct ImproveOptions
{
    int rounds = 8;                       ///< outer rounds of (split/collapse) + flips + smoothing; >= 0
    bool remesh = true;                   ///< split edges longer than 4/3 target, collapse shorter than 4/5
    int finalRoundsWithoutRemesh = 3;     ///< the last rounds only flip and smooth (valence settles); >= 0
    double targetEdgeVoxels = 1.0;        ///< target edge length in voxels of phi's level; > 0
    bool flips = true;                    ///< flip edges that lower the valence deviation from 6
    double maxFlipDihedralDegrees = 40.0; ///< only flip edges whose two normals differ by less (0..180)
    int smoothingIterations = 2;          ///< tangential smoothing steps per round; >= 0
    double smoothingDamping = 0.5;        ///< fraction of the tangential move applied per step (0..1]
    int newtonSteps = 4;                  ///< pull-back steps p -= phi g/|g|^2 after smoothing; >= 0
    double maxNormalChangeDegrees = 60.0; ///< a flip/collapse/move may turn a normal by at most this (0..180)
    double minAreaVoxels2 = 1e-6;         ///< triangles below this area (voxels^2) are degenerate
    /// > 0: a flip, split, collapse or smoothing move is also refused when a face sample of a changed
    /// triangle would be farther than this from {phi = 0} (first-order |phi|/|grad phi|, voxels), so a
    /// coarse mesh cannot be smoothed across a narrow gap (a sulcus). 0 = no error guard. >= 0
    double maxErrorVoxels = 0.0;
};

struct ImproveStats
{
    size_t flips = 0;
    size_t splits = 0;
    size_t collapses = 0;
    size_t rejectedMoves = 0;   ///< smoothing moves undone because a triangle would fold or degenerate
    size_t rejectedError = 0;   ///< edits refused by the error guard (maxErrorVoxels)
    double minAngleMeanBefore = 0.0, minAngleMeanAfter = 0.0;   ///< degrees
    double below30Before = 0.0, below30After = 0.0;             ///< share of triangles, 0..1
    double valence6Before = 0.0, valence6After = 0.0;           ///< share of vertices, 0..1
    double seconds = 0.0;
};

/// Improve the base mesh's triangle shapes and valences before refinement (goes beyond the paper:
/// red 1-to-4 splits keep angles, so the final mesh's shape quality is mostly the base mesh's).
/// Each round (an isotropic remesher in the manner of Botsch & Kobbelt 2004): (c) split edges longer
/// than 4/3 target at the pulled-back midpoint, collapse edges shorter than 4/5 target when no edge
/// becomes long (skipped in the last finalRoundsWithoutRemesh rounds); (a) flip edges whose flip lowers
/// sum (valence - 6)^2 over the four vertices without dropping the smaller min angle below
/// min(old, 25 deg), or raises the min angle by 5 deg at equal valence cost, on nearly flat edges only;
/// (b) tangential smoothing towards the area-weighted centroid of the incident triangles' centroids,
/// Jacobi into a buffer, each vertex then pulled back by newtonSteps Newton steps, moves that would fold
/// or degenerate a triangle undone in index order.
/// Measured at 16^3..32^3 (sphere, torus, thin shell, vessel; after decimate()): min-angle mean
/// 41-44 -> 52-54 deg, share below 30 deg 2-5% -> 0 (0.9% on the 16^3 vessel), valence-6 share
/// 0.41-0.72 -> 0.70-0.82, about 23% fewer triangles; 0.03-0.6 s for 0.6k-9k triangles.
/// `phi` is the normalized field (phi < 0 inside) of the level the base mesh came from; vertices moved by
/// smoothing or created by splits are pulled back onto {phi = 0} of trilinear phi with a few Newton steps.
/// Topology (components, genus) is kept: every edit is checked locally and undone when it would break the
/// closed oriented 2-manifold. Serial, deterministic. Cost O(rounds * triangles).
ImproveStats improve_base_mesh(Mesh& mesh, const openvdb::FloatGrid& phi,
                               const ImproveOptions& options = {});

/// Options of coarsen_base_mesh(). Lengths in voxels of the level of `phi` (its voxel size).
struct CoarsenOptions
{
    double targetEdgeVoxels = 3.0;        ///< edges shorter than this are collapse candidates; > 0
    double maxEdgeVoxels = 4.5;           ///< no collapse creates an edge longer than this; >= target
    double maxErrorVoxels = 0.3;          ///< every face sample of a new triangle within this first-order
                                          ///< distance |phi|/|grad phi| of {phi = 0}; > 0
    double maxNormalChangeDegrees = 60.0; ///< a new triangle turns its normal by at most this (0..180)
    double maxGradientAngleDegrees = 60.0; ///< and its normal is within this of grad phi at its centroid (0..180)
    double minAngleDegrees = 15.0;        ///< new triangles keep a smallest angle of at least
                                          ///< min(this, the worst one they replace) (0..60)
    int maxValence = 10;                  ///< the merged vertex has at most this many neighbours (>= 4)
    int passes = 3;                       ///< sweeps over all edges (each re-queues what changed); >= 1
    int newtonSteps = 4;                  ///< pull-back steps onto {phi = 0} for the merged vertex; >= 0
    /// true: half-edge collapses (the merged vertex takes one endpoint's position, so every vertex stays an
    /// input vertex); false: the midpoint pulled onto {phi = 0}
    bool keepInputVertices = false;
    double minAreaVoxels2 = 1e-4;         ///< triangles below this area (voxels^2) are degenerate; > 0
};

struct CoarsenStats
{
    size_t trianglesBefore = 0, trianglesAfter = 0;
    size_t collapses = 0;
    size_t rejectedLink = 0;     ///< collapses refused by the link condition or a valence limit
    size_t rejectedShape = 0;    ///< ... by a normal turn, a fold, a small angle or a long edge:
    size_t rejectedTurn = 0;     ///<     of which by a normal turn or a fold
    size_t rejectedAngle = 0;    ///<     by a small angle
    size_t rejectedLong = 0;     ///<     by a long edge
    size_t rejectedError = 0;    ///< ... because a face sample would leave the error bound
    double seconds = 0.0;
};

/// Topology-preserving, error-bounded coarsening of a fine (marching-cubes) mesh of {phi = 0} (beyond the
/// paper: for a pyramid the topology guard cut to one level, where the base mesh is as fine as marching
/// cubes and the hierarchy has nothing to refine). Edges shorter than targetEdgeVoxels collapse, shortest
/// first, to their midpoint pulled onto {phi = 0}, unless the collapse breaks the link condition (so the
/// components and genus are kept exactly), or a new triangle would turn its normal beyond the bound, fold
/// against a neighbour, get a small angle or a long edge, or have a face sample (edge midpoints, centroid,
/// the (4,1,1)/6 points) farther than maxErrorVoxels from the surface. The error bound makes the result
/// adaptive: where the surface bends (sulci, thin walls) edges stay short. Every check is done before the
/// edit (nothing is rolled back). Serial, fixed order (length, then vertex indices): deterministic.
/// Cost O(triangles log triangles) plus ~20 trilinear samples per tried collapse.
CoarsenStats coarsen_base_mesh(Mesh& mesh, const openvdb::FloatGrid& phi, const CoarsenOptions& options = {});

/// Shape measures used by the stats and the tests.
/// (Valence = number of incident triangles: meant for closed meshes.)
struct MeshQuality
{
    double minAngleMean = 0.0;   ///< mean over triangles of the smallest angle, degrees
    double minAngleMin = 0.0;    ///< smallest angle of the mesh, degrees
    double below30 = 0.0;        ///< share of triangles with a smallest angle below 30 degrees
    double below10 = 0.0;        ///< share below 10 degrees
    double valence6 = 0.0;       ///< share of vertices with valence 6
    double edgeMean = 0.0;       ///< mean edge length, world units
};
MeshQuality mesh_quality(const Mesh& mesh);

namespace detail {

/// Local, journaled edit kernel for closed oriented manifold triangle meshes, shared by the base-mesh
/// repair, decimate() and improve_base_mesh(). Edits are applied, then checked locally (fans of the
/// touched vertices are single closed cycles of >= 3 triangles; touched triangles are not degenerate and
/// do not turn their normal by more than a bound) and rolled back if the check fails.
class MeshEditor
{
public:
    explicit MeshEditor(const Mesh& mesh);

    std::vector<Vec3> points;
    std::vector<Tri> tris;
    std::vector<char> triAlive, vertAlive;
    std::vector<std::vector<int>> vertTris;   ///< alive triangles incident to each vertex

    /// Triangles of edge (u,v): t0 holds u->v, t1 holds v->u. false when the edge does not exist.
    bool edgeTriangles(int u, int v, int& t0, int& t1) const;
    /// Opposite vertex of edge (u,v) in triangle t.
    int opposite(int t, int u, int v) const;
    std::vector<int> neighbours(int v) const;   ///< sorted unique
    int valence(int v) const { return int(vertTris[v].size()); }

    // Raw edits (journaled when a transaction is open). Return false if the edit cannot even be applied.
    bool collapse(int keep, int remove, const Vec3& position);
    bool flip(int u, int v);
    /// Split edge (u,v) at position: returns the new vertex or -1.
    int split(int u, int v, const Vec3& position);
    void move(int v, const Vec3& position);

    void begin();
    void commit();
    void rollback();
    /// Check the touched vertices' fans and the touched triangles' shape; minArea in world units^2,
    /// cosMaxTurn: cosine of the largest allowed normal turn of a touched triangle.
    bool checkTouched(double minArea, double cosMaxTurn) const;

    Vec3 normal(int t) const;   ///< unnormalized (twice the area)
    Mesh toMesh() const;        ///< compact: drop dead vertices and triangles (order kept)

private:
    void touchTri(int t);
    void touchVert(int v);
    bool fanOk(int v) const;
    bool inTx = false;
    std::vector<std::pair<int, Tri>> oldTris;
    std::vector<int> oldTriAlive;  // parallel to oldTris
    std::vector<std::pair<int, Vec3>> oldPoints;
    std::vector<std::pair<int, std::vector<int>>> oldVertTris;
    std::vector<char> oldVertAlive;  // parallel to oldPoints
    std::vector<std::pair<int, int>> newParent;  // (new triangle, triangle it was split from)
    size_t pointsSizeAtBegin = 0, trisSizeAtBegin = 0;
};

} // namespace detail
} // namespace vdb_isofit
