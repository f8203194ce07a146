#include "vdb_isofit/mesh.h"
#include <iostream>
int main() {
  vdb_isofit::Mesh m;
  m.points = {{0,0,0},{1,0,0},{0,1,0},{0,0,1}};
  m.triangles = {{0,2,1},{0,1,3},{0,3,2},{1,2,3}};
  std::cout << "valid " << vdb_isofit::validate(m).ok() << " volume " << vdb_isofit::enclosed_volume(m) << "\n";
}
