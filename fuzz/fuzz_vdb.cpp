/// libFuzzer target: read_volume() and list_grids() on a .vdb (the CLI's input path).
#include "fuzz_input.h"
#include "vdb_isofit/volume.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size)
{
    return vdb_isofit_fuzz::run(data, size, ".vdb", [](const std::string& path) {
        vdb_isofit::list_grids(path);
        vdb_isofit::read_volume(path);
    });
}
