#include "coordinator/ancestry.h"

#include <unordered_map>

#include "absl/strings/str_cat.h"
#include "glog/logging.h"
#include "wire/experiment_config.h"

namespace mlin {

void EncodeAncestry(absl::Span<const std::shared_ptr<const LineageNode>> nodes,
                    v1::Checkpoint* c) {
  CHECK_EQ(static_cast<int>(nodes.size()), c->parents_size());
  std::unordered_map<const LineageNode*, int> index;
  std::vector<const LineageNode*> chain;
  c->set_format(kCheckpointFormat);
  c->clear_ancestry();
  for (size_t i = 0; i < nodes.size(); ++i) {
    // The unseen part of this lineage, newest first; then stored oldest
    // first, so every entry's parent comes before it.
    chain.clear();
    for (const LineageNode* n = nodes[i].get(); n && !index.count(n);
         n = n->parent.get()) {
      chain.push_back(n);
    }
    for (auto it = chain.rbegin(); it != chain.rend(); ++it) {
      const LineageNode* n = *it;
      v1::LineageEntry* e = c->add_ancestry();
      if (n->parent) {
        e->set_parent(index.at(n->parent.get()));
        e->set_seed(n->step.seed);
        e->set_sigma(n->step.sigma);
        e->set_skip(n->step.skip);
        e->set_lr_rule(ToProto(n->step.lr_rule));
        e->set_lr_sd(n->step.lr_sd);
      } else {
        e->set_parent(-1);
        e->set_seed(n->init.seed);
        e->set_init_kind(ToProto(n->init.config.policy_init));
        e->set_init_sigma(n->init.config.initial_sigma);
        e->set_init_learning_rate(n->init.config.initial_learning_rate);
      }
      e->set_built(n->built);
      e->set_learning_rate(n->learning_rate);
      e->set_param_hash(n->param_hash);
      index[n] = c->ancestry_size() - 1;
    }
    c->mutable_parents(static_cast<int>(i))
        ->set_lineage(index.at(nodes[i].get()));
  }
}

absl::Status CheckCheckpointFormat(const v1::Checkpoint& c) {
  if (c.format() == kCheckpointFormat) return absl::OkStatus();
  return absl::DataLossError(absl::StrCat(
      "checkpoint: format ", c.format() == 0 ? 1 : c.format(),
      c.format() == 0 ? " (parents stored as parameters, written before "
                        "lineage genomes)"
                      : "",
      "; this build reads format ", kCheckpointFormat,
      ": finish that run with the mlin release that wrote it, or start it "
      "again in a new --run_dir"));
}

absl::StatusOr<std::vector<std::shared_ptr<const LineageNode>>> DecodeAncestry(
    const v1::Checkpoint& c, int obs_dim) {
  auto bad = [](const std::string& what) {
    return absl::DataLossError(absl::StrCat("checkpoint: ", what));
  };
  if (absl::Status st = CheckCheckpointFormat(c); !st.ok()) return st;
  std::vector<std::shared_ptr<const LineageNode>> entries;
  entries.reserve(c.ancestry_size());
  for (int i = 0; i < c.ancestry_size(); ++i) {
    const v1::LineageEntry& e = c.ancestry(i);
    const std::string f = absl::StrCat("ancestry[", i, "]");
    std::shared_ptr<const LineageNode> node;
    if (e.parent() == -1) {
      LineageInit init;
      init.seed = e.seed();
      auto kind = PolicyInitFromProto(e.init_kind(), f + ".init_kind");
      if (!kind.ok()) return bad(std::string(kind.status().message()));
      init.config.policy_init = *kind;
      init.config.initial_sigma = e.init_sigma();
      init.config.initial_learning_rate = e.init_learning_rate();
      init.config.obs_dim = obs_dim;  // the run's environment (SPEC §6)
      if (absl::Status st = CheckInit(init, f); !st.ok()) {
        return bad(std::string(st.message()));
      }
      node = LineageNode::Root(init);
    } else {
      if (e.parent() < 0 || e.parent() >= i) {
        return bad(absl::StrCat(f, ".parent = ", e.parent(),
                                " is out of range [-1, ", i - 1,
                                "] (parents come first)"));
      }
      MutationStep step;
      step.seed = e.seed();
      step.sigma = e.sigma();
      step.skip = e.skip();
      step.lr_sd = e.lr_sd();
      auto rule = LearningRateRuleFromProto(e.lr_rule(), f + ".lr_rule");
      if (!rule.ok()) return bad(std::string(rule.status().message()));
      step.lr_rule = *rule;
      if (absl::Status st = CheckStep(step, f); !st.ok()) {
        return bad(std::string(st.message()));
      }
      if (entries[e.parent()]->depth >= kMaxLineageSteps) {
        return bad(
            absl::StrCat(f, " is deeper than ", kMaxLineageSteps, " steps"));
      }
      node = LineageNode::Child(entries[e.parent()], step);
    }
    if (e.built() &&
        !(e.learning_rate() >= 0 && e.learning_rate() <= kMaxLearningRate)) {
      return bad(absl::StrCat(f, ".learning_rate = ", e.learning_rate(),
                              " is out of range [0, ", kMaxLearningRate, "]"));
    }
    node->built = e.built();
    node->learning_rate = e.learning_rate();
    node->param_hash = e.param_hash();
    entries.push_back(std::move(node));
  }
  std::vector<std::shared_ptr<const LineageNode>> parents;
  for (int i = 0; i < c.parents_size(); ++i) {
    const int k = c.parents(i).lineage();
    if (k < 0 || k >= c.ancestry_size()) {
      return bad(absl::StrCat("parents[", i, "].lineage = ", k,
                              " is out of range [0, ", c.ancestry_size() - 1,
                              "]"));
    }
    if (!entries[k]->built) {
      return bad(absl::StrCat("parents[", i, "].lineage = ", k,
                              " names a genome that was never evaluated"));
    }
    parents.push_back(entries[k]);
  }
  return parents;
}

}  // namespace mlin
