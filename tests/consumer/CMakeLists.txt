# A downstream project: proves find_package(vdb_isofit) + vdb_isofit::vdb_isofit work after install.
cmake_minimum_required(VERSION 3.18)
project(consumer CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(vdb_isofit CONFIG REQUIRED)
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE vdb_isofit::vdb_isofit)
