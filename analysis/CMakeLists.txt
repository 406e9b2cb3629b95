# mlin_analysis: the adaptation test of Tables 1-2 and the exports behind the
# figures (trajectories, instinct arrow maps), which mlinctl's adapt,
# trajectories and arrows commands run. It evaluates on local threads or on
# remote workers, so it needs the coordinator's evaluators (gRPC). The rest of
# this folder is the Python and shell that turn results/ into docs/.
if(MLIN_BUILD_SERVICE)
  add_library(mlin_analysis analysis.cc)
  target_link_libraries(mlin_analysis PUBLIC mlin_coordinator_rpc)
endif()
