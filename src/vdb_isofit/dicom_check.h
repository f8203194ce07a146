#pragma once
/// @file dicom_check.h
/// Bounded reading of DICOM files: a walk of a file's data element structure against its size, made before
/// GDCM parses any of it. Debian's GDCM 3.0 keeps its asserts, and it asserts on a stream that ends inside
/// an element (gdcmReader.cxx `is.good()`, gdcmFileMetaInformation.cxx, gdcmItem.h, gdcmDataSet.txx): a
/// DICOM file cut short anywhere in its File Meta Information or in a sequence then aborts the whole
/// process instead of failing one read. Measured on a 17 KB GDCM-written CT file cut at every length up to
/// 1400 bytes: 338 of the cut lengths aborted (132-375: the meta group; 768-1022: items of sequences), the
/// others ended in an error that called the file "not a format vdb_isofit reads".
///
/// What is walked (DICOM PS3.5 section 7): the 128-byte preamble and "DICM" (or a stream without them
/// that starts with a group 0002 or 0008 element), the File Meta Information (explicit VR little endian),
/// then the data set in its transfer syntax (implicit VR little endian, explicit VR little or big endian;
/// a deflated data set is not walked): every element header complete, every defined length within the
/// bytes left, and every undefined length (sequences, items, encapsulated pixel data) closed by its
/// delimiter before the end of the file, and the meta group within its announced length. Explicit-VR
/// sequences of defined length are walked into. Also refused, because GDCM asserts on them when it builds
/// the image: an Image Orientation (Patient) (0020,0037) that is not 6 numbers, a Samples per Pixel
/// (0028,0002) of 0 or above 4, an item tag or a sequence delimiter inside an item. Where the structure is
/// not one this walk knows (a VR that is not two capital letters, an undefined length on another VR,
/// nesting beyond 64 levels) it stops there and leaves the rest to GDCM, so it refuses only what is
/// certainly cut short or broken. After it, the same file cut at each of 1477 lengths is one InputError
/// each time; random byte changes still abort in GDCM in 8 of 400 tries (36 before; README "Fuzzing").
///
/// Cost: one pass over the element headers (values are skipped), memory O(1) beyond the file's bytes.

#include <cstddef>
#include <string>

namespace vdb_isofit {

/// True when the `size` bytes at `data` start as a DICOM file does: "DICM" at byte 128, or (no preamble)
/// a first element of group 0002 or 0008, little endian, with a plausible header.
bool looks_like_dicom(const unsigned char* data, size_t size);

/// Walk the DICOM stream of `size` bytes (see the file comment); throws InputError naming `label` (the
/// file's path), the element and the byte offset where it is cut short. Does nothing for bytes that do not
/// look like DICOM (looks_like_dicom()).
void check_dicom_bytes(const unsigned char* data, size_t size, const std::string& label);

/// check_dicom_bytes() on the file at `path` (memory-mapped; only the element headers are touched); returns
/// whether it looks like DICOM (then it passed the walk). Does nothing, and returns false, for a path that
/// is not a non-empty regular file (the reader then names that problem).
bool check_dicom_file(const std::string& path);

} // namespace vdb_isofit
