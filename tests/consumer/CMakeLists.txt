# A downstream project: proves find_package(vdb_isofit) + vdb_isofit::vdb_isofit work after install.
cmake_minimum_required(VERSION 3.18)
project(consumer CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(vdb_isofit CONFIG REQUIRED)
# A shared vdb_isofit keeps ITK, libnifti2 and libznz private (vdb_isofitConfig.cmake.in): finding the
# package must not load ITK, and the consumer links without it.
get_target_property(VDB_ISOFIT_TYPE vdb_isofit::vdb_isofit TYPE)
message(STATUS "vdb_isofit::vdb_isofit is a ${VDB_ISOFIT_TYPE}")
if(VDB_ISOFIT_TYPE STREQUAL "SHARED_LIBRARY" AND (TARGET ITKCommon OR DEFINED ITK_VERSION))
  message(FATAL_ERROR "find_package(vdb_isofit) loaded ITK, which a shared vdb_isofit does not need")
endif()
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE vdb_isofit::vdb_isofit)
