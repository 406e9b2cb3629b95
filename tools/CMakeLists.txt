add_executable(mlin_eval mlin_eval.cc)
target_link_libraries(mlin_eval PRIVATE mlin_core mlin_cli absl::flags absl::flags_parse
  absl::strings absl::str_format)

if(MLIN_BUILD_SERVICE)
  add_library(mlin_analysis analysis.cc)
  target_link_libraries(mlin_analysis PUBLIC mlin_coordinator_rpc)
  add_executable(mlinctl mlinctl.cc)
  target_link_libraries(mlinctl PRIVATE mlin_analysis mlin_rpc mlin_health_client absl::flags
    absl::flags_parse absl::str_format)
endif()
