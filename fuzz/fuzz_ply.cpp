/// libFuzzer target: read_mesh() on a .ply file.
#include "fuzz_input.h"
#include "vdb_isofit/mesh_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size)
{
    return vdb_isofit_fuzz::run(data, size, ".ply", [](const std::string& path) { vdb_isofit::read_mesh(path); });
}
