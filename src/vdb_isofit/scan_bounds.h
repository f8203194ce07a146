#pragma once
/// @file scan_bounds.h
/// Bounded reading of the scans ITK reads (issue 11 item 1): ITK allocates the whole image its header
/// announces (ImageFileReader::Update) before reading one voxel, and MetaIO also allocates the announced
/// CompressedDataSize, so a few hundred bytes saying "sizes: 100000 100000 100000" would take terabytes.
/// This checks what a NRRD or MetaImage header announces against the bytes its data can really deliver,
/// before ITK reads the data.

#include <cstdint>
#include <string>

namespace vdb_isofit {

/// What ITK's header pass found (ImageIOBase after ReadImageInformation).
struct AnnouncedScan
{
    std::string format;        ///< "nrrd" or "metaimage" (other formats: nothing is checked)
    uint64_t voxels = 0;       ///< product of all dimensions (all axes, also those above the third)
    uint64_t bytesPerVoxel = 0;///< component size times components, > 0
};

/// Called before ITK parses the header (other formats than "nrrd" and "metaimage": nothing is checked).
/// NRRD: throws InputError for a field line over 512 bytes (teem quotes a line it refuses into a 1 KB
/// message buffer), and for data files that are folders, not regular files, missing, or a list or pattern
/// check_announced_size() refuses (teem formats the pattern's names and opens the first data file while
/// ITK reads the header). MetaImage: throws for a record that comes twice, names or copied values too
/// long for MetaIO's char[255], and an NDims that is not a whole number from 1 to 10: MetaIO reads as
/// many values for every NDims-sized field (DimSize, ElementSpacing, Offset, ...) as NDims says, each
/// failed extraction taking a moment, and keeps 10 dimensions at most (metaImage.h, m_DimSize[10]);
/// measured: "NDims = 444444444444444444444444444443" in a 342-byte .mha kept ReadImageInformation busy
/// past libFuzzer's 20 s timeout (mha fuzz target). Cost: reading the header (up to 1 MB) once.
void check_header_fields(const std::string& path, const std::string& format);

/// Throws InputError when the data of the NRRD / MetaImage file `path` cannot hold `scan`'s voxels:
/// - raw data: header-announced bytes > bytes in the file after the header (attached) or in the data
///   file(s) (detached: "data file:", ElementDataFile; regular files only, so /dev/zero holds nothing);
/// - gzip/zlib data: the same against the bytes the stream inflates to, counted without keeping them and
///   only up to the announced size (so the check costs at most one decompression of the real data);
///   MetaImage's CompressedDataSize must fit in the file too;
/// - text data (ascii, hex): at least one byte per voxel.
/// A NRRD list or pattern of data files ("data file: LIST", "slice%03d.raw 1 40 1") is bounded by the files
/// it names, each like a single data file; a pattern's name may hold one %d (width of two digits at most)
/// besides "%%", its numbers lie within 10^9, and up to 10^5 files (ITK's reader hands the pattern to
/// sprintf). MetaImage lists and patterns are refused. A data file that is not a regular file (a device,
/// a pipe) is refused (NRRD's data files are checked by check_header_fields(), which must run first).
/// Cost: reading the header again (up to 1 MB), plus one inflate pass for compressed data; memory O(64 KB).
void check_announced_size(const std::string& path, const AnnouncedScan& scan);

} // namespace vdb_isofit
