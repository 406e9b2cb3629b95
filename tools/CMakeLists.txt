add_executable(mlin_eval mlin_eval.cc)
target_link_libraries(mlin_eval PRIVATE mlin_core mlin_cli absl::flags absl::flags_parse
  absl::strings absl::str_format)

if(MLIN_BUILD_SERVICE)
  # mlin_analysis (analysis/) runs the adapt, trajectories and arrows commands.
  add_executable(mlinctl mlinctl.cc)
  target_link_libraries(mlinctl PRIVATE mlin_analysis mlin_rpc mlin_health_client absl::flags
    absl::flags_parse absl::str_format)
endif()
