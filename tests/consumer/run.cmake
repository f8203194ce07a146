# The package as users install it: `cmake --install` into a scratch prefix, then
#  1. a downstream CMake project finds it (find_package(vdb_isofit)), builds against it and runs;
#  2. every installed tool runs from the prefix (RPATH $ORIGIN/../lib, no LD_LIBRARY_PATH), and the
#     installed CLI meshes a small sphere the consumer wrote;
#     it also meshes a small NRRD scan (ITK's reader, through the installed library);
#  3. the prefix is moved elsewhere and the CLI still runs (nothing points back to the build tree or the
#     first prefix).
file(REMOVE_RECURSE ${WORK})
set(PREFIX ${WORK}/prefix)
execute_process(COMMAND ${CMAKE_COMMAND} --install ${BUILD_DIR} --prefix ${PREFIX}
  RESULT_VARIABLE rc OUTPUT_QUIET)
if(rc)
  message(FATAL_ERROR "cmake --install failed: ${rc}")
endif()
# The consumer is compiled by the library's own compiler: a sanitizer build (scripts/build_asan.sh, clang)
# exports -fsanitize=address,undefined, which only that compiler's runtime satisfies.
execute_process(COMMAND ${CMAKE_COMMAND} -S ${SRC} -B ${WORK}/build -DCMAKE_PREFIX_PATH=${PREFIX}
  -DCMAKE_CXX_COMPILER=${CXX_COMPILER}
  RESULT_VARIABLE rc)
if(rc)
  message(FATAL_ERROR "configuring the consumer failed: ${rc}")
endif()
execute_process(COMMAND ${CMAKE_COMMAND} --build ${WORK}/build RESULT_VARIABLE rc)
if(rc)
  message(FATAL_ERROR "building the consumer failed: ${rc}")
endif()
execute_process(COMMAND ${WORK}/build/consumer ${WORK}/sphere.vdb RESULT_VARIABLE rc OUTPUT_VARIABLE out)
message(STATUS "consumer: ${out}")
if(rc OR NOT out MATCHES "valid 1 volume 0.16666" OR NOT EXISTS ${WORK}/sphere.vdb)
  message(FATAL_ERROR "consumer did not run as expected: rc=${rc} out=${out}")
endif()

# The loader must find libvdb_isofit.so through the binaries' own RPATH.
set(ENV{LD_LIBRARY_PATH} "")
function(run_installed what expect)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  message(STATUS "${what}: rc=${rc} ${out}")
  if(rc OR NOT out MATCHES "${expect}")
    message(FATAL_ERROR "${what} failed: rc=${rc}\nstdout: ${out}\nstderr: ${err}")
  endif()
endfunction()
foreach(tool vdb_isofit vdb_isofit_convert vdb_isofit_synth)
  if(NOT EXISTS ${PREFIX}/bin/${tool})
    message(FATAL_ERROR "${tool} is not installed in ${PREFIX}/bin")
  endif()
endforeach()
run_installed("installed vdb_isofit --version" "^vdb_isofit [0-9]" ${PREFIX}/bin/vdb_isofit --version)
run_installed("installed vdb_isofit_convert --help" "usage: vdb_isofit_convert" ${PREFIX}/bin/vdb_isofit_convert --help)
run_installed("installed vdb_isofit_synth --help" "usage: vdb_isofit_synth" ${PREFIX}/bin/vdb_isofit_synth --help)
run_installed("installed vdb_isofit on a sphere" "" ${PREFIX}/bin/vdb_isofit ${WORK}/sphere.vdb
  -o ${WORK}/sphere.ply --stats ${WORK}/sphere.json --quiet)
file(READ ${WORK}/sphere.json stats)
string(JSON tris ERROR_VARIABLE jerr GET "${stats}" output triangles)
if(jerr OR NOT EXISTS ${WORK}/sphere.ply OR tris LESS 100)
  message(FATAL_ERROR "the installed CLI wrote no usable mesh: triangles=${tris} ${jerr}")
endif()
message(STATUS "installed vdb_isofit on a sphere: ${tris} triangles")

# A scan through ITK from the prefix: a 12^3 ASCII NRRD (a ball of 1000 in 0, voxel 1.5 mm), as 3D Slicer
# writes the header.
set(values "")
foreach(k RANGE 11)
  foreach(j RANGE 11)
    foreach(i RANGE 11)
      math(EXPR d2 "(${i} - 6) * (${i} - 6) + (${j} - 6) * (${j} - 6) + (${k} - 6) * (${k} - 6)")
      if(d2 LESS 17)
        string(APPEND values "1000 ")
      else()
        string(APPEND values "0 ")
      endif()
    endforeach()
  endforeach()
endforeach()
file(WRITE ${WORK}/ball.nrrd "NRRD0004\ntype: short\ndimension: 3\nspace: left-posterior-superior\nsizes: 12 12 12\n"
  "space directions: (1.5,0,0) (0,1.5,0) (0,0,1.5)\nkinds: domain domain domain\nencoding: ascii\n"
  "space origin: (-9,-9,-9)\n\n${values}\n")
run_installed("installed vdb_isofit on a NRRD scan" "" ${PREFIX}/bin/vdb_isofit ${WORK}/ball.nrrd --iso 500
  -o ${WORK}/ball.ply --stats ${WORK}/ball.json --quiet)
file(READ ${WORK}/ball.json stats)
string(JSON tris ERROR_VARIABLE jerr GET "${stats}" output triangles)
string(JSON frame ERROR_VARIABLE ferr GET "${stats}" input world_frame)
if(jerr OR ferr OR NOT EXISTS ${WORK}/ball.ply OR tris LESS 20 OR NOT frame STREQUAL "RAS")
  message(FATAL_ERROR "the installed CLI wrote no usable mesh of the NRRD scan: triangles=${tris} frame=${frame} ${jerr} ${ferr}")
endif()
message(STATUS "installed vdb_isofit on a NRRD scan: ${tris} triangles, world frame ${frame}")

file(RENAME ${PREFIX} ${WORK}/moved)
run_installed("moved vdb_isofit --version" "^vdb_isofit [0-9]" ${WORK}/moved/bin/vdb_isofit --version)
