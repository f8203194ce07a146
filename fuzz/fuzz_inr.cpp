/// libFuzzer target: read_inr() on an .inr (plain or gzip: zlib tells them apart).
#include "fuzz_input.h"
#include "vdb_isofit/scan_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size)
{
    return vdb_isofit_fuzz::run(data, size, ".inr", [](const std::string& path) { vdb_isofit::read_inr(path); });
}
