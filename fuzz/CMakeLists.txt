# libFuzzer targets, one per reader (see README "Fuzzing" and scripts/fuzz.sh). Built only with
# -DVDB_ISOFIT_FUZZ=ON and clang: the library is then compiled with coverage and AddressSanitizer
# (top-level CMakeLists.txt), the targets link libFuzzer's main.
foreach(reader vdb nifti inr nrrd mha ply obj off)
  add_executable(fuzz_${reader} fuzz_${reader}.cpp)
  target_link_libraries(fuzz_${reader} PRIVATE vdb_isofit)
  target_compile_options(fuzz_${reader} PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_options(fuzz_${reader} PRIVATE -fsanitize=fuzzer,address,undefined)
endforeach()
