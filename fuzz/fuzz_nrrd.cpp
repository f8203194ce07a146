/// libFuzzer target: read_scan() on a .nrrd (attached data; ITK's NrrdImageIO behind the project's checks).
#include "fuzz_input.h"
#include "vdb_isofit/scan_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size)
{
    return vdb_isofit_fuzz::run(data, size, ".nrrd", [](const std::string& path) { vdb_isofit::read_scan(path); });
}
