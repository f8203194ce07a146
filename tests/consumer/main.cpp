// A downstream program: uses vdb_isofit's API and, through the dependencies find_package(vdb_isofit)
// exports, OpenVDB's own (no find_package(OpenVDB) in this project). With an argument it also writes a
// small level-set sphere there, the input of run.cmake's real run of the installed CLI.
#include "vdb_isofit/mesh.h"

#include <openvdb/io/File.h>
#include <openvdb/openvdb.h>
#include <openvdb/tools/LevelSetSphere.h>

#include <iostream>

int main(int argc, char** argv)
{
    vdb_isofit::Mesh m;
    m.points = {{0,0,0},{1,0,0},{0,1,0},{0,0,1}};
    m.triangles = {{0,2,1},{0,1,3},{0,3,2},{1,2,3}};
    std::cout << "valid " << vdb_isofit::validate(m).ok() << " volume " << vdb_isofit::enclosed_volume(m) << "\n";
    if (argc > 1) {
        openvdb::initialize();
        // Radius 10 world units, voxel 0.5: a 40-voxel sphere, meshed in well under a second.
        auto sphere = openvdb::tools::createLevelSetSphere<openvdb::FloatGrid>(10.0f, openvdb::Vec3f(0.0f), 0.5f);
        sphere->setName("surface");
        openvdb::io::File file(argv[1]);
        file.write({sphere});
        file.close();
        std::cout << "wrote " << argv[1] << "\n";
    }
}
