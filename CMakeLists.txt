cmake_minimum_required(VERSION 3.18)
# C: ITKConfig.cmake loads every ITK module, and its HDF5 check compiles a C test.
project(vdb_isofit VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
option(VDB_ISOFIT_BUILD_TESTS "Build the Catch2 test suite" ON)
option(VDB_ISOFIT_BUILD_BENCH "Build the benchmark helpers in bench/" ON)
option(VDB_ISOFIT_FUZZ "Build the libFuzzer targets in fuzz/ (clang only; see scripts/fuzz.sh)" OFF)

list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake")
include(GNUInstallDirs)
# Installed executables find libvdb_isofit.so next to them, relative to their own location, so an
# installed tree runs from any prefix (and after being moved) without LD_LIBRARY_PATH. The build tree
# keeps CMake's absolute build RPATH; `cmake --install` rewrites it to this one.
if(NOT DEFINED CMAKE_INSTALL_RPATH AND NOT IS_ABSOLUTE "${CMAKE_INSTALL_LIBDIR}")
  file(RELATIVE_PATH VDB_ISOFIT_BIN_TO_LIB "/prefix/${CMAKE_INSTALL_BINDIR}" "/prefix/${CMAKE_INSTALL_LIBDIR}")
  set(CMAKE_INSTALL_RPATH "$ORIGIN/${VDB_ISOFIT_BIN_TO_LIB}")
endif()
include(FindOpenVDBDebian)
find_package(TBB REQUIRED)
find_package(Threads REQUIRED)

# The library: one .h/.cpp pair per pipeline stage (see README "Architecture").
file(GLOB VDB_ISOFIT_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/vdb_isofit/*.cpp)
add_library(vdb_isofit ${VDB_ISOFIT_SOURCES})
add_library(vdb_isofit::vdb_isofit ALIAS vdb_isofit)
target_include_directories(vdb_isofit PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/src>
  $<INSTALL_INTERFACE:include>)
target_link_libraries(vdb_isofit PUBLIC OpenVDB::openvdb TBB::tbb Threads::Threads)
# Scan input (scan_io.h): ITK 5.2 (Debian libinsighttoolkit5-dev) reads NRRD, MetaImage, MINC and DICOM
# (GDCM); only its IO modules are used. INR (no ITK reader) is parsed in scan_io.cpp with zlib; NIfTI is read
# with libnifti2 (scan_io.h says why not with ITK). ITKIONIFTI must stay out: its bundled libITKniftiio
# exports the same symbols as libnifti2 (nifti_image_read, ...) with NIfTI-1 layouts.
# ITKGDCM and ITKMINC (the libraries under ITKIOGDCM and ITKIOMINC): scan_itk.cpp routes GDCM's and
# libminc's messages away from stderr itself (gdcm::Trace, milog_set_verbosity).
set(VDB_ISOFIT_ITK_MODULES ITKCommon ITKIOImageBase ITKIONRRD ITKIOMeta ITKIOGDCM ITKIOMINC ITKGDCM ITKMINC)
find_package(ITK 5.2 REQUIRED COMPONENTS ${VDB_ISOFIT_ITK_MODULES})
# NIfTI through Debian's libnifti2-dev (nifti2_io.h reads NIfTI-1 and -2). Its installed CMake package names
# library paths that do not exist on Debian, so find the files directly.
find_path(VDB_ISOFIT_NIFTI_INCLUDE_DIR nifti2_io.h PATH_SUFFIXES nifti REQUIRED)
find_library(VDB_ISOFIT_NIFTI2_LIBRARY NAMES nifti2 REQUIRED)
find_library(VDB_ISOFIT_ZNZ_LIBRARY NAMES znz REQUIRED)
find_package(ZLIB REQUIRED)
target_include_directories(vdb_isofit PRIVATE ${VDB_ISOFIT_NIFTI_INCLUDE_DIR})
target_link_libraries(vdb_isofit PRIVATE ${VDB_ISOFIT_NIFTI2_LIBRARY} ${VDB_ISOFIT_ZNZ_LIBRARY})
target_include_directories(vdb_isofit SYSTEM PRIVATE ${ITK_INCLUDE_DIRS})
# clang (the sanitizer/fuzz tree): Debian's ITK headers know only GCC; cmake/itk_clang_compat.h says why.
# Only on the files that include ITK (the other files' command lines stay as they are).
set(VDB_ISOFIT_ITK_CLANG_COMPAT $<$<CXX_COMPILER_ID:Clang>:-include ${CMAKE_CURRENT_SOURCE_DIR}/cmake/itk_clang_compat.h>)
set_source_files_properties(src/vdb_isofit/scan_itk.cpp PROPERTIES COMPILE_OPTIONS "${VDB_ISOFIT_ITK_CLANG_COMPAT}")
target_link_libraries(vdb_isofit PRIVATE ${ITK_LIBRARIES})
# zlib is public: the INR reader uses it, and the tests write gzip-compressed scans with it.
target_link_libraries(vdb_isofit PUBLIC ZLIB::ZLIB)
target_compile_definitions(vdb_isofit PUBLIC VDB_ISOFIT_VERSION="${PROJECT_VERSION}")
target_compile_options(vdb_isofit PRIVATE -Wall -Wextra -Wpedantic)
set_target_properties(vdb_isofit PROPERTIES POSITION_INDEPENDENT_CODE ON)
if(VDB_ISOFIT_FUZZ)
  # The readers under libFuzzer: coverage feedback and AddressSanitizer/UBSan in the library itself.
  target_compile_options(vdb_isofit PRIVATE -fsanitize=fuzzer-no-link,address,undefined -g)
  target_link_options(vdb_isofit PUBLIC -fsanitize=address,undefined)
  add_subdirectory(fuzz)
endif()

add_subdirectory(tools)

if(VDB_ISOFIT_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(VDB_ISOFIT_BUILD_BENCH AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/bench/CMakeLists.txt)
  add_subdirectory(bench)
endif()

install(TARGETS vdb_isofit EXPORT vdb_isofitTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY src/vdb_isofit DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} FILES_MATCHING PATTERN "*.h")
# Other CMake projects: find_package(vdb_isofit CONFIG REQUIRED) + target_link_libraries(app vdb_isofit::vdb_isofit)
# after `cmake --install`, or add_subdirectory(vdb_isofit) and the same target name.
include(CMakePackageConfigHelpers)
set(VDB_ISOFIT_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/vdb_isofit)
install(EXPORT vdb_isofitTargets NAMESPACE vdb_isofit:: DESTINATION ${VDB_ISOFIT_CMAKE_DIR})
# The config asks for ITK only when the installed library is static (see vdb_isofitConfig.cmake.in).
get_target_property(VDB_ISOFIT_LIBRARY_TYPE vdb_isofit TYPE)
configure_package_config_file(cmake/vdb_isofitConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/vdb_isofitConfig.cmake INSTALL_DESTINATION ${VDB_ISOFIT_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/vdb_isofitConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/vdb_isofitConfig.cmake
  ${CMAKE_CURRENT_BINARY_DIR}/vdb_isofitConfigVersion.cmake cmake/FindOpenVDBDebian.cmake
  DESTINATION ${VDB_ISOFIT_CMAKE_DIR})
