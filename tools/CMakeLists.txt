add_executable(mlin_eval mlin_eval.cc)
target_link_libraries(mlin_eval PRIVATE mlin_core absl::flags absl::flags_parse
  absl::strings absl::str_format)
