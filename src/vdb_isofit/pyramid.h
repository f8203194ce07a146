#pragma once
/// @file pyramid.h
/// The max-dilation volume pyramid f^0, f^1, ..., f^L of the paper, section 3, eq. 2, on the sparse tree.
///
/// In the normalized convention of field.h (phi < 0 inside) eq. 2's maximum of the gray values becomes
/// the MINIMUM of phi over each 2x2x2 block of level l-1: phi^l(I) = min_{d in {0,1}^3} phi^(l-1)(2I + d).
/// A coarse voxel is active when any of its 8 fine voxels is; inactive values (and tiles) are reduced the
/// same way, so the background keeps its meaning (outside for fog volumes; for level sets, the side the
/// flood-filled inactive value says). The background value is unchanged.
///
/// Alignment: the coarse sample I sits at the CENTRE of its 2x2x2 block: level-l index i maps to level-0
/// index 2^l i + (2^l - 1)/2 (the transform of level l is that of level 0, pre-scaled by 2^l and
/// pre-translated by (2^l - 1)/2 voxels of level 0; voxel size 2^l h).
/// Why the enclosing property (inside of S^l contains inside of S^(l-1), both trilinear) holds with it:
/// at its own position a coarse sample is the minimum of the 8 fine samples around it, while the fine
/// trilinear field there is their average, so phi^l <= phi^(l-1) at every coarse sample; the centred
/// placement makes this bound symmetric (no half-voxel shift of S^l towards -x,-y,-z), so between samples
/// the coarse interpolant stays below the fine one wherever the fine field varies by at most about one
/// value step per voxel (true for level sets, smooth fog ramps and every test shape; checked on random
/// blobs at every level). It can fail only around features thinner than about one fine voxel, where fine
/// trilinear interpolation creates an inside region between samples that a 2x2x2 minimum does not see.
/// Placing the coarse sample at the block's lowest corner instead breaks the property for ~1.5% of the
/// inside points of a thin shell (measured on issue 2).
///
/// Level count: PyramidOptions::levels > 0 is taken as given. Automatic (levels == 0): levels are added
/// while (a) the coarsest level keeps at least minVoxelsAcross voxels across the smallest side of the
/// object's bounding box (significant components of S^0), (b) l < maxLevels, and (c) the topology guard
/// passes: the marching-cubes surface of phi^l at 0 has the same number of significant components and
/// the same Euler characteristic (summed over them) as level 0's. A component is significant when its area
/// is at least speckAreaFraction of the whole surface's area (0.1%, the benchmark's rule) and at least
/// speckMinArea voxels (of that level) squared: specks of noise (common in MRI and CT) are ignored.
/// Measured on the real scans (significant components / Euler characteristic, marching cubes on the
/// input's side, see marching_cubes() in volume.h): MRI brain level 0 3/-26 (genus 16, as OpenVDB MC),
/// level 1 2/-8: max dilation closes its sulcal handles at once, so the guard keeps one level (see
/// ExtractOptions::coarsenGuardedBase in fit.h for what such a run can do); CT skull (anisotropic voxels
/// in index space, volume.h) level 0 2/0 (genus 2), level 1 2/0, level 2 3/4: two levels.
/// Cost: one pass O(active voxels of f^0) for the pyramid (each level costs 1/8 of the previous); the
/// automatic rule adds, per level, OpenVDB's cell marking (O(active voxels)) and a count over the surface
/// cells (mc_topology.h: the marching-cubes surface's V, E, F per component without building the mesh).

#include <openvdb/openvdb.h>

#include <string>
#include <vector>

namespace vdb_isofit {

struct PyramidOptions
{
    int levels = 0;                  ///< total number of levels incl. level 0; 0 = automatic; range 0..16
    int maxLevels = 6;               ///< automatic: at most this many levels (1..16)
    int minVoxelsAcross = 8;         ///< automatic: voxels of the coarsest level across the object (>= 1)
    bool topologyGuard = true;       ///< automatic: refuse levels whose surface topology differs from level 0's
    double speckAreaFraction = 0.001; ///< guard: components below this fraction of the surface area are specks (0..1)
    double speckMinArea = 64.0;      ///< guard: components below this area (voxels^2 of the level measured) are specks (>= 0)
};

/// Topology of the marching-cubes surface {phi = 0} of one level, specks excluded.
struct SurfaceTopology
{
    int components = 0;          ///< significant components
    int eulerCharacteristic = 0; ///< sum over significant components of V - E + F
    int specks = 0;              ///< components ignored as specks
    size_t triangles = 0;        ///< triangles of the whole MC surface (quads counted as two)
    openvdb::BBoxd bounds;       ///< world bounding box of the significant components
};

/// What build_pyramid() did.
struct PyramidStats
{
    int levels = 0;                    ///< levels built (L+1)
    bool automatic = false;            ///< levels chosen by the automatic rule
    int sizeLimit = 0;                 ///< levels the size rule (minVoxelsAcross, maxLevels) allowed
    int refusedByGuard = 0;            ///< sizeLimit - levels when the topology guard stopped (else 0)
    std::string reason;                ///< one line: why the level count is what it is
    std::vector<size_t> activeVoxels;  ///< per level
    std::vector<double> voxelSize;     ///< per level, world units (2^l h)
    std::vector<SurfaceTopology> topology; ///< per level, when the guard ran (automatic mode)
    double seconds = 0.0;              ///< building the levels
    double secondsGuard = 0.0;         ///< of which in the topology guard
};

struct Pyramid
{
    std::vector<openvdb::FloatGrid::Ptr> levels; ///< phi^0 (the input, shared), phi^1, ..., phi^L
    PyramidStats stats;
};

/// One max-dilation step, eq. 2 in phi: min over each 2x2x2 block, parallel over coarse leaves, the same
/// result for any thread count. The result's transform follows the centred alignment above relative to
/// `fine` (voxel size doubled). Cost O(active voxels + tiles of `fine`).
openvdb::FloatGrid::Ptr max_dilate(const openvdb::FloatGrid& fine);

/// The transform of level l for a level-0 transform (centred alignment, see above).
openvdb::math::Transform::Ptr level_transform(const openvdb::math::Transform& level0, int level);

/// MC surface topology of {phi = 0} (volumeToMesh, adaptivity 0, as marching_cubes() in volume.h sees phi),
/// specks as in PyramidOptions. Counted from the cells (count_mc_surface, mc_topology.h), not meshed:
/// exactly the components and V - E + F of the polygon mesh; areas from volumeToMesh's vertex positions.
/// h0 (level 0's voxel size) is unused: the absolute threshold is in voxels of phi's own level.
/// A density's values are negated and restored in place (with_marching_cubes_input), so phi must not be
/// read concurrently.
SurfaceTopology surface_topology(openvdb::FloatGrid& phi, double h0, const PyramidOptions& options = {});

/// Build the pyramid of a normalized phi^0 (volume.h). Throws OptionError for options out of range.
Pyramid build_pyramid(openvdb::FloatGrid::Ptr phi0, const PyramidOptions& options = {});

} // namespace vdb_isofit
