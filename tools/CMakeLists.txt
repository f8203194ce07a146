add_executable(vdb_isofit_cli vdb_isofit.cpp)
set_target_properties(vdb_isofit_cli PROPERTIES OUTPUT_NAME vdb_isofit)
target_link_libraries(vdb_isofit_cli PRIVATE vdb_isofit)
target_compile_options(vdb_isofit_cli PRIVATE -Wall -Wextra -Wpedantic)
install(TARGETS vdb_isofit_cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# Companion tool: NIfTI / INR scan -> .vdb (a fog FloatGrid "density" with the scan's voxel size and origin).
add_executable(vdb_isofit_convert vdb_isofit_convert.cpp)
target_link_libraries(vdb_isofit_convert PRIVATE vdb_isofit)
target_compile_options(vdb_isofit_convert PRIVATE -Wall -Wextra -Wpedantic)
install(TARGETS vdb_isofit_convert RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# The benchmark's synthetic CT-like volumes (shell, torus, vessel) as .vdb with an iso_value metadata.
add_executable(vdb_isofit_synth vdb_isofit_synth.cpp)
target_link_libraries(vdb_isofit_synth PRIVATE vdb_isofit)
target_compile_options(vdb_isofit_synth PRIVATE -Wall -Wextra -Wpedantic)
install(TARGETS vdb_isofit_synth RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# Measurement of the foundation stages against volumeToMesh (README numbers; not a test).
add_executable(vdb_isofit_measure vdb_isofit_measure.cpp)
target_link_libraries(vdb_isofit_measure PRIVATE vdb_isofit)
target_compile_options(vdb_isofit_measure PRIVATE -Wall -Wextra -Wpedantic)
