add_executable(lifetime_bench lifetime_bench.cc)
target_link_libraries(lifetime_bench PRIVATE mlin_core benchmark::benchmark)

if(MLIN_BUILD_SERVICE)
  add_executable(dispatch_bench dispatch_bench.cc)
  target_link_libraries(dispatch_bench PRIVATE mlin_coordinator_rpc mlin_worker_rpc
    benchmark::benchmark)
endif()
