# The benchmark (issue 4): a reference mesher, a mesh comparison tool, and the driver run_bench.py.
# Run everything with:  python3 bench/run_bench.py --build build
add_executable(mc_reference mc_reference.cpp)
target_link_libraries(mc_reference PRIVATE vdb_isofit)
target_include_directories(mc_reference PRIVATE ${PROJECT_SOURCE_DIR}/tools)
target_compile_options(mc_reference PRIVATE -Wall -Wextra -Wpedantic)

add_executable(mesh_compare mesh_compare.cpp)
target_link_libraries(mesh_compare PRIVATE vdb_isofit)
target_include_directories(mesh_compare PRIVATE ${PROJECT_SOURCE_DIR}/tools)
target_compile_options(mesh_compare PRIVATE -Wall -Wextra -Wpedantic)

# bench-smoke: the driver on the smallest case, checking that every metric was produced (never speed).
find_package(Python3 COMPONENTS Interpreter)
if(Python3_Interpreter_FOUND)
  add_test(NAME bench-smoke
    COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/run_bench.py --smoke --check --no-fetch
            --build ${CMAKE_BINARY_DIR} --out ${CMAKE_CURRENT_BINARY_DIR}/smoke)
  set_tests_properties(bench-smoke PROPERTIES LABELS bench-smoke TIMEOUT 900)
  # The synthetic cases have the topology they were built with (shell 2/0, torus 1/1, vessel 1/0).
  add_test(NAME bench-synth-topology
    COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/run_bench.py --synth-check
            --build ${CMAKE_BINARY_DIR} --out ${CMAKE_CURRENT_BINARY_DIR})
  set_tests_properties(bench-synth-topology PROPERTIES LABELS bench TIMEOUT 600)
else()
  message(WARNING "python3 not found: the bench-smoke test is not registered")
endif()

# The comparison tool's distance machinery against closed forms and brute force.
add_test(NAME bench-mesh-compare-selftest COMMAND mesh_compare --self-test)
set_tests_properties(bench-mesh-compare-selftest PROPERTIES LABELS bench)
