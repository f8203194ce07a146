#pragma once
/// @file volume.h
/// Volume input: read one scalar grid from a .vdb file, or a medical scan (any file or DICOM folder
/// scan_io.h reads: read_volume() dispatches, so the CLI stays thin), or take an in-memory grid; decide
/// once which side is the material, and produce the normalized field phi^0 that every later stage uses.
///
/// Convention (see field.h): phi = s * (f - iso) with s = +1 for level sets and s = -1 for fog/density
/// volumes, so phi < 0 inside the material. This is the only place in vdb_isofit that knows which input
/// convention a grid uses; no later stage asks again.
///
/// - Fog / density volumes (GRID_FOG_VOLUME, and GRID_UNKNOWN/GRID_STAGGERED float grids such as
///   converted CT or MRI scans): the material has values ABOVE the iso-value. Without an iso-value the
///   default is the grid's "iso_value" metadata (float, double, int32 or int64) if it has one (vdb_isofit_synth and
///   --write-pyramid write it), else the midpoint of the grid's value range (active values and
///   background); either way with a line in Volume::warnings, which for the midpoint also gives the
///   range and the Otsu threshold (iso_value.h) as the suggested value. VolumeOptions::isoAuto uses
///   that Otsu threshold (--iso auto).
/// - Level sets (GRID_LEVEL_SET): inside is BELOW the iso-value; default iso 0 (or the "iso_value" metadata).
/// - DoubleGrid input is converted to float (phi is a FloatGrid).
/// - Anisotropic voxels (e.g. CT 0.5 x 0.5 x 1.25 mm), and any other linear transform that is not an
///   axis-aligned uniform scale (an oblique scan's rotation, a gantry tilt's shear): by default
///   (Anisotropy::Auto) as Anisotropy::IndexSpace up to a stretch of 2 (spacing ratio 1 : 2), resampled
///   beyond it. With Anisotropy::IndexSpace phi keeps the input's own samples and gets a
///   cubic working transform, voxel h = the smallest spacing, axis-aligned, index (0,0,0) at the input's
///   world position of index (0,0,0). Every stage works there, where voxels are cubic (the pyramid's
///   2x2x2 blocks, FastSweeping and the fit assume it), and Volume::to_input_world() maps results back
///   through the input's transform (extract() does it for the output meshes, write_pyramid() for the
///   grids). The map is affine, so the surface found is exactly the input's trilinear iso-surface and
///   marching cubes on the input's own cells gives the same topology as OpenVDB's mesher on the input;
///   distances and angles are measured in the working space, within the spacing ratio of the world's.
///   Anisotropy::Resample instead resamples the values to cubic voxels at the smallest spacing, trilinear
///   (OpenVDB's BoxSampler at each voxel's own position, in parallel over output leaves: the same grid for
///   any thread count and run, which OpenVDB's GridTransformer does not give; level sets get a signed flood
///   fill after, so that their values are resampled rather than rebuilt through a mesh): finer, but new
///   samples change the topology of thin parts (the CGAL CT skull: 1 component / genus 4 against OpenVDB
///   MC's 2 / 2 on the input).
/// - Non-linear (frustum) transforms are rejected with an InputError.
///
/// Reading is bounded: the file's structure is checked against its size first (vdb_check.h), so a corrupt file fails at
/// once with an InputError and OpenVDB never allocates more than a small multiple of the file; the grid is then read with
/// delayed loading and every leaf decoded in read_volume(), in parallel over leaves (the read stage is the whole I/O).
///
/// Paper: section 3 (the input f^0 and the iso-value v).

#include <openvdb/openvdb.h>

#include <functional>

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

/// What read_volume() does with voxels that are not cubic.
enum class Anisotropy
{
    /// IndexSpace while the transform stretches some direction at most VolumeOptions::resampleAboveStretch
    /// times more than another, else Resample unless that multiplies the voxels by more than 16 (then
    /// IndexSpace, with a warning: memory stays bounded by the file) (default). Why: the index-space fit's triangles are
    /// well-shaped in index space and stretched by the transform in world units; measured on a CT-like torus
    /// with spacing 1 x 1 x r: under 30 degrees in world units 0.00% (r <= 1.75), 0.06% (2), 2.9% (2.5),
    /// 7.6% (3); resampled, 0.00-0.02% at every r, for about twice the time.
    Auto,
    IndexSpace,  ///< keep the samples, work in a cubic index space, map results to the input's world
    Resample,    ///< resample trilinearly to cubic voxels of the smallest spacing
    Refuse       ///< InputError
};

struct VolumeOptions
{
    std::string gridName;             ///< grid to read; empty = the first float or double grid in the file
    std::optional<double> iso;        ///< iso-value, input units; empty = "iso_value" metadata, else 0 (level set) / midpoint (fog)
    bool isoAuto = false;             ///< true (and no iso): the Otsu threshold of the histogram (fog; level sets: 0)
    std::string series;               ///< DICOM folder input with several series: the series UID to read
    VolumeKind kind = VolumeKind::Auto; ///< override the convention the grid class implies
    Anisotropy anisotropy = Anisotropy::Auto; ///< what to do with non-cubic voxels (see above)
    double anisotropyTolerance = 1e-6; ///< relative spread of the voxel spacings still taken as cubic (>= 0)
    /// Anisotropy::Auto resamples when the largest singular value of the transform's linear part exceeds
    /// the smallest by more than this factor (the spacing ratio for axis-aligned voxels; >= 1)
    double resampleAboveStretch = 2.0;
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
    std::string isoSource;            ///< "option", "metadata", "otsu", "midpoint" or "level set zero"
    std::string worldFrame;           ///< the input's "world_frame" metadata ("RAS" for scans), else empty
    double sign = -1.0;               ///< s: +1 level set, -1 fog
    double voxelSize = 1.0;           ///< h, world units (cubic: of phi's working transform, or after resampling)
    openvdb::Vec3d inputVoxelSize{1.0}; ///< the input's voxel spacing, world units
    bool resampled = false;           ///< true when anisotropic voxels were resampled
    /// The input's transform when phi works in a cubic index space (Anisotropy::IndexSpace on non-cubic
    /// voxels); null when phi's transform is the input's own.
    openvdb::math::Transform::ConstPtr inputTransform;
    size_t activeVoxels = 0;          ///< active voxels of phi^0
    float phiMin = 0.0f, phiMax = 0.0f; ///< range of phi^0 over active values and background
    double secondsRead = 0.0;         ///< opening and reading the file (0 for make_volume)
    double secondsPrepare = 0.0;      ///< conversion, normalization, resampling, checks
    std::vector<std::string> warnings; ///< one line each (defaulted iso, resampling, conversions)

    /// A point of phi's world (where every stage works) in the input's world; the identity unless
    /// inputTransform is set.
    openvdb::Vec3d to_input_world(const openvdb::Vec3d& p) const
    {
        return inputTransform ? inputTransform->indexToWorld(phi->transform().worldToIndex(p)) : p;
    }
    /// true when to_input_world() mirrors (negative determinant): triangles must then be reversed to stay
    /// wound outward.
    bool input_world_mirrors() const;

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

/// The same without the copy: a density's phi is negated in place for the meshing and restored exactly
/// (bit for bit, also on exceptions) before returning. For large levels (the guard meshes level 0); phi
/// must not be read concurrently meanwhile.
IsoPolygons marching_cubes_in_place(openvdb::FloatGrid& phi, double isoPhi = 0.0);

/// The grid and iso-value marching_cubes() gives OpenVDB's mesher, for counting that surface without
/// meshing it (mc_topology.h): calls mesh(g, iso) with g = phi itself for a level set, or phi negated in
/// place for a density (restored bit for bit afterwards, also on exceptions), tagged GRID_LEVEL_SET, and
/// iso = the (possibly shifted) iso-value in g's values; "inside" for the mesher is g < iso. Returns the
/// shift (phi units, as IsoPolygons::isoShift). phi must not be read concurrently meanwhile.
double with_marching_cubes_input(openvdb::FloatGrid& phi, double isoPhi,
                                 const std::function<void(const openvdb::FloatGrid&, double)>& mesh);

/// Names and value types of the grids in a .vdb file ("name [float]", ...). Reads metadata only.
/// Throws InputError when the file is missing, unreadable or not a .vdb.
std::vector<std::string> list_grids(const std::string& path);

/// Read and normalize one grid of a .vdb file, or the volume of a scan (is_scan_path(): read_scan(), grid
/// name "density", options.gridName ignored, options.series for DICOM folders). Cost: reading the grid plus
/// O(active voxels). Throws InputError (missing, unreadable, not a .vdb or scan, truncated, no such grid,
/// non-scalar, empty, frustum transform, and read_scan()'s errors), NoSurfaceError (the iso-value is
/// crossed by no voxel), OptionError (bad options).
Volume read_volume(const std::string& path, const VolumeOptions& options = {});

/// Normalize an in-memory FloatGrid or DoubleGrid (for tests and tools). Same checks as read_volume();
/// options.gridName is ignored. The input grid is not modified.
Volume make_volume(openvdb::GridBase::ConstPtr grid, const VolumeOptions& options = {});

} // namespace vdb_isofit
