/// libFuzzer target: read_nifti() on an uncompressed .nii (gzip is zlib's; its bytes reach the same parser).
#include "fuzz_input.h"
#include "vdb_isofit/scan_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size)
{
    return vdb_isofit_fuzz::run(data, size, ".nii", [](const std::string& path) { vdb_isofit::read_nifti(path); });
}
