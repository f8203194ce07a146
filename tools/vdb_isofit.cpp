// vdb_isofit CLI — placeholder until the foundation stages land (see issue 2/3).
#include <cstdio>
#include <cstring>

int main(int argc, char* argv[])
{
    if (argc > 1 && std::strcmp(argv[1], "--version") == 0) {
        std::printf("vdb_isofit %s\n", VDB_ISOFIT_VERSION);
        return 0;
    }
    std::fprintf(stderr, "vdb_isofit: not yet implemented (foundation in progress)\n");
    return 1;
}
