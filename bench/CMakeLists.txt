# The benchmark (issue 4): a reference mesher, a mesh comparison tool, and the driver run_bench.py.
# Run everything with:  python3 bench/run_bench.py --build build
add_executable(mc_reference mc_reference.cpp)
target_link_libraries(mc_reference PRIVATE vdb_isofit)
target_compile_options(mc_reference PRIVATE -Wall -Wextra -Wpedantic)

add_executable(mesh_compare mesh_compare.cpp)
target_link_libraries(mesh_compare PRIVATE vdb_isofit)
target_compile_options(mesh_compare PRIVATE -Wall -Wextra -Wpedantic)
