add_executable(mlin_eval mlin_eval.cc)
target_link_libraries(mlin_eval PRIVATE mlin_core mlin_cli absl::flags absl::flags_parse
  absl::strings absl::str_format)

if(MLIN_BUILD_SERVICE)
  # mlin_analysis (analysis/) runs the adapt, trajectories and arrows commands.
  add_executable(mlinctl mlinctl.cc mlinctl_runs.cc)
  target_link_libraries(mlinctl PRIVATE mlin_analysis mlin_rpc mlin_health_client absl::flags
    absl::flags_parse absl::str_format)
endif()

if(MLIN_WITH_MUJOCO)
  # States of a few SafetyPointGoal episodes for tests/safety_reference.py.
  add_executable(safety_states safety_states.cc)
  target_link_libraries(safety_states PRIVATE mlin_core)
endif()
