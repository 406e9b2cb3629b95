add_executable(lifetime_bench lifetime_bench.cc)
target_link_libraries(lifetime_bench PRIVATE mlin_core benchmark::benchmark)
