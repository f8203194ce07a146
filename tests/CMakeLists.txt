find_package(Catch2 2 REQUIRED)
include(Catch)
# One test file per stage plus end-to-end; every test_*.cpp here joins the suite.
file(GLOB VDB_ISOFIT_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
file(GLOB VDB_ISOFIT_TEST_HELPERS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/helpers*.cpp)
# scan_fixtures.cpp: the test scan and its writers in every format (ITK, GDCM, libnifti2), for the
# format and CLI tests only (the soak below links no ITK).
add_executable(vdb_isofit_tests main.cpp soak.cpp scan_fixtures.cpp ${VDB_ISOFIT_TEST_SOURCES} ${VDB_ISOFIT_TEST_HELPERS})
target_link_libraries(vdb_isofit_tests PRIVATE vdb_isofit Catch2::Catch2)
# The format tests write their scans with ITK's and GDCM's own writers (test_scan_formats.cpp).
target_include_directories(vdb_isofit_tests SYSTEM PRIVATE ${ITK_INCLUDE_DIRS} ${VDB_ISOFIT_NIFTI_INCLUDE_DIR})
set_source_files_properties(scan_fixtures.cpp test_scan_bounds.cpp PROPERTIES COMPILE_OPTIONS "${VDB_ISOFIT_ITK_CLANG_COMPAT}")
target_link_libraries(vdb_isofit_tests PRIVATE ${ITK_LIBRARIES} ${VDB_ISOFIT_NIFTI2_LIBRARY} ${VDB_ISOFIT_ZNZ_LIBRARY})
target_compile_definitions(vdb_isofit_tests PRIVATE
  VDB_ISOFIT_CLI="$<TARGET_FILE:vdb_isofit_launcher>"
  VDB_ISOFIT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# Test files go to each test case's own fresh directory (helpers.h temp_dir), never to a fixed path.
add_dependencies(vdb_isofit_tests vdb_isofit_cli vdb_isofit_launcher)
# --warn NoTests: a name CTest cannot pass whole (a ';' splits it into two) matches no test case and then
# fails instead of passing with nothing run (found in session 19: four cases had never run under CTest).
catch_discover_tests(vdb_isofit_tests EXTRA_ARGS --warn NoTests)

# The random-volume soak over any seed range (scripts/soak.sh runs 1000; the CTest [soak] case runs 30).
add_executable(vdb_isofit_soak soak_main.cpp soak.cpp ${VDB_ISOFIT_TEST_HELPERS})
target_link_libraries(vdb_isofit_soak PRIVATE vdb_isofit)

# The installed package works for another CMake project (find_package + vdb_isofit::vdb_isofit).
add_test(NAME package-consumer
  COMMAND ${CMAKE_COMMAND}
    -DBUILD_DIR=${CMAKE_BINARY_DIR} -DCXX_COMPILER=${CMAKE_CXX_COMPILER} -DSRC=${CMAKE_CURRENT_SOURCE_DIR}/consumer
    -DWORK=${CMAKE_CURRENT_BINARY_DIR}/consumer -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run.cmake)
set_tests_properties(package-consumer PROPERTIES LABELS package TIMEOUT 600)

# vdb_isofit's outputs (PLY and OBJ meshes, the --write-pyramid .vdb) imported in Debian's headless Blender:
# counts, boxes and grid names as Blender sees them. Skipped (exit 77), not passed, without Blender.
add_test(NAME blender-import
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/blender/run.sh $<TARGET_FILE_DIR:vdb_isofit_launcher>
    ${CMAKE_CURRENT_BINARY_DIR}/blender)
set_tests_properties(blender-import PROPERTIES LABELS blender SKIP_RETURN_CODE 77 TIMEOUT 600)
