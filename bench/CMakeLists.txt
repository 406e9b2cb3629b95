add_executable(lifetime_bench lifetime_bench.cc)
target_link_libraries(lifetime_bench PRIVATE mlin_core benchmark::benchmark)

# Safety Gym's PointGoal on MuJoCo (bench/safety_speed.sh runs it beside
# MuJoCo's own mujoco-testspeed).
if(MLIN_WITH_MUJOCO)
  add_executable(safety_bench safety_bench.cc)
  target_link_libraries(safety_bench PRIVATE mlin_core benchmark::benchmark)
endif()

if(MLIN_BUILD_SERVICE)
  add_executable(dispatch_bench dispatch_bench.cc)
  target_link_libraries(dispatch_bench PRIVATE mlin_coordinator_rpc mlin_worker_rpc
    benchmark::benchmark)
  # The coordinator scale harness's parts (bench/coordinator_scale.py).
  add_executable(stub_workers stub_workers.cc)
  target_link_libraries(stub_workers PRIVATE mlin_wire mlin_rpc absl::flags
    absl::flags_parse)
  add_executable(deep_checkpoint deep_checkpoint.cc)
  target_link_libraries(deep_checkpoint PRIVATE mlin_coordinator_lib absl::flags
    absl::flags_parse)
  if(MLIN_BUILD_TESTS)
    # The harness end to end on a tiny row (its figures are not checked).
    add_test(NAME coordinator_scale_harness
      COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/coordinator_scale_test.py
        --build_dir=${CMAKE_BINARY_DIR})
    set_tests_properties(coordinator_scale_harness PROPERTIES TIMEOUT 300
      RUN_SERIAL TRUE)
  endif()
endif()

# Exhaustive accuracy of the float tanh and logistic function (not a Google
# Benchmark: a checker, run by hand; docs/PERFORMANCE.md).
add_executable(fmath_accuracy fmath_accuracy.cc)
target_link_libraries(fmath_accuracy PRIVATE mlin_core)
