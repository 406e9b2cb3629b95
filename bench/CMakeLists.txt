add_executable(lifetime_bench lifetime_bench.cc)
target_link_libraries(lifetime_bench PRIVATE mlin_core benchmark::benchmark)

if(MLIN_BUILD_SERVICE)
  add_executable(dispatch_bench dispatch_bench.cc)
  target_link_libraries(dispatch_bench PRIVATE mlin_coordinator_rpc mlin_worker_rpc
    benchmark::benchmark)
endif()

# Exhaustive accuracy of the float tanh and logistic function (not a Google
# Benchmark: a checker, run by hand; docs/PERFORMANCE.md).
add_executable(fmath_accuracy fmath_accuracy.cc)
target_link_libraries(fmath_accuracy PRIVATE mlin_core)
