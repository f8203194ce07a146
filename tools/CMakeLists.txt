# The CLI proper, vdb_isofit-core, lives in libexec; users run the launcher `vdb_isofit` (bin), which
# starts it once with huge pages for the heap (huge_pages.h, vdb_isofit_launcher.cpp).
add_executable(vdb_isofit_cli vdb_isofit.cpp)
set_target_properties(vdb_isofit_cli PROPERTIES OUTPUT_NAME vdb_isofit-core)
target_link_libraries(vdb_isofit_cli PRIVATE vdb_isofit)
target_compile_options(vdb_isofit_cli PRIVATE -Wall -Wextra -Wpedantic)
# Same $ORIGIN-relative library path as the top level gives bin/, from libexec/ (when it gave one).
if(DEFINED VDB_ISOFIT_BIN_TO_LIB AND NOT IS_ABSOLUTE "${CMAKE_INSTALL_LIBEXECDIR}")
  file(RELATIVE_PATH VDB_ISOFIT_LIBEXEC_TO_LIB "/prefix/${CMAKE_INSTALL_LIBEXECDIR}" "/prefix/${CMAKE_INSTALL_LIBDIR}")
  set_target_properties(vdb_isofit_cli PROPERTIES INSTALL_RPATH "$ORIGIN/${VDB_ISOFIT_LIBEXEC_TO_LIB}")
endif()
install(TARGETS vdb_isofit_cli RUNTIME DESTINATION ${CMAKE_INSTALL_LIBEXECDIR})

add_executable(vdb_isofit_launcher vdb_isofit_launcher.cpp)
set_target_properties(vdb_isofit_launcher PROPERTIES OUTPUT_NAME vdb_isofit)
file(RELATIVE_PATH VDB_ISOFIT_BIN_TO_LIBEXEC "/prefix/${CMAKE_INSTALL_BINDIR}" "/prefix/${CMAKE_INSTALL_LIBEXECDIR}")
target_compile_definitions(vdb_isofit_launcher PRIVATE VDB_ISOFIT_BIN_TO_LIBEXEC="${VDB_ISOFIT_BIN_TO_LIBEXEC}")
target_compile_options(vdb_isofit_launcher PRIVATE -Wall -Wextra -Wpedantic)
add_dependencies(vdb_isofit_launcher vdb_isofit_cli)
install(TARGETS vdb_isofit_launcher RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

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
