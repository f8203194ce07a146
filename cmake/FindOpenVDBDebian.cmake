# Locate the FindOpenVDB.cmake module that Debian's libopenvdb-dev installs under
# <libdir>/<multiarch>/cmake/OpenVDB, add it to CMAKE_MODULE_PATH, then run it.
# We do not vendor a copy: the module must match the installed OpenVDB.
if(NOT TARGET OpenVDB::openvdb)
  find_path(VDB_ISOFIT_OPENVDB_MODULE_DIR FindOpenVDB.cmake
    PATHS /usr/lib/${CMAKE_LIBRARY_ARCHITECTURE}/cmake/OpenVDB
          /usr/lib/cmake/OpenVDB /usr/local/lib/cmake/OpenVDB
          ${CMAKE_PREFIX_PATH}
    PATH_SUFFIXES lib/cmake/OpenVDB lib/${CMAKE_LIBRARY_ARCHITECTURE}/cmake/OpenVDB
    NO_DEFAULT_PATH)
  if(NOT VDB_ISOFIT_OPENVDB_MODULE_DIR)
    message(FATAL_ERROR "FindOpenVDB.cmake not found: install libopenvdb-dev (scripts/install_deps.sh)")
  endif()
  list(APPEND CMAKE_MODULE_PATH "${VDB_ISOFIT_OPENVDB_MODULE_DIR}")
  find_package(OpenVDB REQUIRED COMPONENTS openvdb)
endif()
