add_executable(mlin_eval mlin_eval.cc)
target_link_libraries(mlin_eval PRIVATE mlin_core mlin_cli absl::flags absl::flags_parse
  absl::strings absl::str_format)

if(MLIN_BUILD_SERVICE)
  # mlin_analysis (analysis/) runs the adapt, trajectories and arrows commands.
  # The run commands (submit, sweep, runs, cancel) as a library: their grid
  # expansion has a test.
  add_library(mlin_ctl_runs mlinctl_runs.cc)
  target_include_directories(mlin_ctl_runs PUBLIC ${PROJECT_SOURCE_DIR})
  target_link_libraries(mlin_ctl_runs PUBLIC mlin_rpc mlin_wire absl::strings
    absl::str_format)
  add_executable(mlinctl mlinctl.cc)
  target_link_libraries(mlinctl PRIVATE mlin_ctl_runs mlin_analysis mlin_rpc
    mlin_health_client absl::flags absl::flags_parse absl::str_format)
  if(MLIN_BUILD_TESTS)
    add_executable(mlinctl_runs_test mlinctl_runs_test.cc)
    target_link_libraries(mlinctl_runs_test PRIVATE mlin_ctl_runs GTest::gtest_main)
    gtest_discover_tests(mlinctl_runs_test DISCOVERY_TIMEOUT 60)
  endif()
endif()

if(MLIN_WITH_MUJOCO)
  # States of a few SafetyPointGoal episodes for tests/safety_reference.py.
  add_executable(safety_states safety_states.cc)
  target_link_libraries(safety_states PRIVATE mlin_core)
endif()
