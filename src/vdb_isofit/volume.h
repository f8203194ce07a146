#pragma once
/// @file volume.h
/// Volume input: read one scalar grid from a .vdb file (or take an in-memory grid), decide once which side
/// is the material, and produce the normalized field phi^0 that every later stage uses.
///
/// Convention (see field.h): phi = s * (f - iso) with s = +1 for level sets and s = -1 for fog/density
/// volumes, so phi < 0 inside the material. This is the only place in vdb_isofit that knows which input
/// convention a grid uses; no later stage asks again.
///
/// - Fog / density volumes (GRID_FOG_VOLUME, and GRID_UNKNOWN/GRID_STAGGERED float grids such as
///   converted CT or MRI scans): the material has values ABOVE the iso-value. Without an iso-value the
///   default is the grid's float/double "iso_value" metadata if it has one (vdb_isofit_synth and
///   --write-pyramid write it), else the midpoint of the grid's value range (active values and
///   background); either way with a line in Volume::warnings.
/// - Level sets (GRID_LEVEL_SET): inside is BELOW the iso-value; default iso 0 (or the "iso_value" metadata).
/// - DoubleGrid input is converted to float (phi is a FloatGrid).
/// - Anisotropic voxels (e.g. CT 0.5 x 0.5 x 1.25 mm) are resampled to isotropic voxels at the smallest
///   spacing with OpenVDB's trilinear (BoxSampler) grid resampling (tools::resampleToMatch for fog
///   volumes; tools::doResampleToMatch, which is what resampleToMatch uses for non-level-sets, followed by
///   a signed flood fill for level sets, so that the level set's values are resampled rather than rebuilt
///   through a mesh). The resampled grid keeps the world position of index (0,0,0) and is axis-aligned.
///   Reason: OpenVDB's FastSweeping, and the pyramid's 2x2x2 blocks, assume cubic voxels.
/// - Non-linear (frustum) transforms are rejected with an InputError.
///
/// Reading disables io::File's delayed loading: the whole grid is read inside read_volume(), so that the
/// "read" stage time is the true I/O cost and a truncated file fails here, with a clear message, instead of
/// at the first voxel access somewhere in a later stage.
///
/// Paper: section 3 (the input f^0 and the iso-value v).

#include <openvdb/openvdb.h>

#include <optional>
#include <string>
#include <vector>

namespace vdb_isofit {

/// Which input convention a grid follows.
enum class VolumeKind
{
    Auto,     ///< decide from the grid class: GRID_LEVEL_SET -> LevelSet, everything else -> Fog
    Fog,      ///< density: material above the iso-value
    LevelSet  ///< signed distance: material below the iso-value
};

struct VolumeOptions
{
    std::string gridName;             ///< grid to read; empty = the first float or double grid in the file
    std::optional<double> iso;        ///< iso-value, input units; empty = "iso_value" metadata, else 0 (level set) / midpoint (fog)
    VolumeKind kind = VolumeKind::Auto; ///< override the convention the grid class implies
    bool resampleAnisotropic = true;  ///< resample non-cubic voxels to cubic (false: InputError instead)
    double anisotropyTolerance = 1e-6; ///< relative spread of the voxel spacings still taken as cubic (>= 0)
};

/// The input, normalized.
struct Volume
{
    openvdb::FloatGrid::Ptr phi;      ///< phi^0 = s (f - iso), phi < 0 inside; cubic voxels, linear transform
    std::string path;                 ///< file it came from (empty for make_volume)
    std::string gridName;             ///< name of the input grid
    openvdb::GridClass inputClass = openvdb::GRID_UNKNOWN; ///< the input's grid class (kept for output)
    std::string inputValueType;       ///< "float" or "double"
    VolumeKind kind = VolumeKind::Fog; ///< the convention decided at input (never Auto)
    double iso = 0.0;                 ///< iso-value, input units
    bool isoDefaulted = false;        ///< true when iso was not given and the default was used
    double sign = -1.0;               ///< s: +1 level set, -1 fog
    double voxelSize = 1.0;           ///< h, world units (cubic, after resampling)
    openvdb::Vec3d inputVoxelSize{1.0}; ///< the input's voxel spacing, world units
    bool resampled = false;           ///< true when anisotropic voxels were resampled
    size_t activeVoxels = 0;          ///< active voxels of phi^0
    float phiMin = 0.0f, phiMax = 0.0f; ///< range of phi^0 over active values and background
    double secondsRead = 0.0;         ///< opening and reading the file (0 for make_volume)
    double secondsPrepare = 0.0;      ///< conversion, normalization, resampling, checks
    std::vector<std::string> warnings; ///< one line each (defaulted iso, resampling, conversions)

    /// phi -> input units: f = iso + s * phi (s = +-1).
    double to_input_units(double phiValue) const { return iso + sign * phiValue; }
};

/// Marching-cubes polygons of {phi = isoPhi} (OpenVDB volumeToMesh, adaptivity 0), wound outward
/// (counter-clockwise seen from phi > 0), in phi's world units.
struct IsoPolygons
{
    std::vector<openvdb::Vec3s> points;
    std::vector<openvdb::Vec3I> triangles;
    std::vector<openvdb::Vec4I> quads;
    double isoShift = 0.0;  ///< phi units: isoPhi + isoShift was meshed (non-zero when samples equal isoPhi)
};

/// true when phi came from a fog/density input (read_volume() tags phi GRID_LEVEL_SET only for level-set
/// inputs, and the pyramid keeps the class).
bool phi_is_density(const openvdb::FloatGrid& phi);

/// Marching cubes of phi as OpenVDB's own mesher sees the *input* grid, so that the surface's topology is
/// the one a user gets from volumeToMesh on their .vdb. Why it matters: volumeToMesh resolves ambiguous
/// cells (two diagonal corners on one side) by its sign convention, values below the iso-value being the
/// "set" side; meshing phi (inside below 0) instead of the density (inside above iso) connects the other
/// side there. On the Colin27 brain that is 82 components / genus 29 against 103 / 16. So a density's phi
/// is meshed negated (a copy of its tree: O(active voxels)), a level set's as it is.
/// Samples exactly at isoPhi (integer scans with an integer iso) would make coincident points whose welding
/// pinches the surface: the iso is then moved by a tiny delta (1e-4 of the largest |phi - isoPhi|, grown
/// until no sample equals it) so that those samples count as inside, as OpenVDB counts samples equal to
/// the iso-value of a density. Cost: the volumeToMesh plus one or two parallel passes over the voxels.
IsoPolygons marching_cubes(const openvdb::FloatGrid& phi, double isoPhi = 0.0);

/// Names and value types of the grids in a .vdb file ("name [float]", ...). Reads metadata only.
/// Throws InputError when the file is missing, unreadable or not a .vdb.
std::vector<std::string> list_grids(const std::string& path);

/// Read and normalize one grid of a .vdb file. Cost: reading the grid plus O(active voxels).
/// Throws InputError (missing, unreadable, not a .vdb, truncated, no such grid, non-scalar, empty,
/// frustum transform), NoSurfaceError (the iso-value is crossed by no voxel), OptionError (bad options).
Volume read_volume(const std::string& path, const VolumeOptions& options = {});

/// Normalize an in-memory FloatGrid or DoubleGrid (for tests and tools). Same checks as read_volume();
/// options.gridName is ignored. The input grid is not modified.
Volume make_volume(openvdb::GridBase::ConstPtr grid, const VolumeOptions& options = {});

} // namespace vdb_isofit
