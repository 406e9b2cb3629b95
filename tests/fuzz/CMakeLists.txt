# libFuzzer targets (clang only): configure a separate build with
#   CXX=clang++ cmake -S . -B build-fuzz -DMLIN_BUILD_FUZZERS=ON ...
# (scripts/fuzz.sh does it and runs each target on the committed corpus).
if(MLIN_BUILD_FUZZERS)
  foreach(f request config checkpoint)
    add_executable(${f}_fuzzer ${f}_fuzzer.cc)
    target_link_libraries(${f}_fuzzer PRIVATE mlin_worker_lib mlin_coordinator_lib)
    target_link_options(${f}_fuzzer PRIVATE -fsanitize=fuzzer)
  endforeach()
  add_executable(http_fuzzer http_fuzzer.cc)
  target_link_libraries(http_fuzzer PRIVATE mlin_http)
  target_link_options(http_fuzzer PRIVATE -fsanitize=fuzzer)
endif()
add_executable(make_fuzz_seeds make_seeds.cc)
target_link_libraries(make_fuzz_seeds PRIVATE mlin_worker_lib mlin_coordinator_lib)
