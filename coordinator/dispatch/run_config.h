// What one run asks of the dispatch parts: its lifetime settings, in the
// forms the parts use them (the wire's, the result bounds, the deadline
// scale). The parts hold none of their own: an EvaluateAll (a Generation)
// carries its run's, so one pool and transport could serve several runs at
// once, each with its own lifetime.
#ifndef MLIN_COORDINATOR_DISPATCH_RUN_CONFIG_H_
#define MLIN_COORDINATOR_DISPATCH_RUN_CONFIG_H_

#include "absl/status/status.h"
#include "common/checks/result_checks.h"
#include "common/learning/lifetime.h"
#include "mlin/v1/service.pb.h"

namespace mlin::dispatch {

struct RunConfig {
  LifetimeConfig lifetime;
  v1::LifetimeConfig lifetime_proto;  // what every request of the run sends
  ResultLimits result_limits;         // CheckAnswers' bounds, made once
  // Whether the lifetime passes the worker's own validation; a call of the
  // run fails with it otherwise (the coordinator's fault, not a worker's).
  absl::Status lifetime_status;
  // ~10 ms per 1,000 steps of one task on one core (with a PPO update),
  // generously: a call's deadline is a multiple of this.
  double expected_seconds_per_task = 0;
};

// Every derived form of `lifetime`, computed once for the run.
RunConfig MakeRunConfig(const LifetimeConfig& lifetime);

}  // namespace mlin::dispatch

#endif  // MLIN_COORDINATOR_DISPATCH_RUN_CONFIG_H_
