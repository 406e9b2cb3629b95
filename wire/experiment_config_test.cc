#include "wire/experiment_config.h"

#include "common/testing/robustness_log.h"
#include "gtest/gtest.h"

namespace mlin {
namespace {

TEST(ExperimentConfigTest, EmptyConfigTakesSpecDefaults) {
  auto p = ParseExperimentText("");
  ASSERT_TRUE(p.ok());
  auto x = ResolveExperiment(*p);
  ASSERT_TRUE(x.ok()) << x.status();
  EXPECT_EQ(x->ga.population, 480);
  EXPECT_EQ(x->ga.num_parents(), 48);
  EXPECT_EQ(x->ga.tasks_per_genome, 4);
  EXPECT_EQ(x->lifetime.exploration_steps, 2000);
  EXPECT_EQ(x->lifetime.env.hazards.size(), 4u);
  EXPECT_EQ(x->lifetime.env.goals.size(), 4u);
  EXPECT_EQ(x->lifetime.ppo.epochs, 4);
  EXPECT_EQ(x->lifetime.explore_action, ActionMode::kInstinct);
  EXPECT_EQ(x->ga.lr_rule, LearningRateRule::kInherited);
  EXPECT_EQ(x->ga.init.policy_init, PolicyInit::kDefault);
  EXPECT_TRUE(x->lifetime.normalizer.normalize_obs);
}

TEST(ExperimentConfigTest, NoHazardsIsExplicitAndNotConfusedWithUnset) {
  auto p = ParseExperimentText(
      "lifetime { env { hazard_layout: HAZARD_LAYOUT_NONE } }");
  ASSERT_TRUE(p.ok());
  auto x = ResolveExperiment(*p);
  ASSERT_TRUE(x.ok());
  EXPECT_TRUE(x->lifetime.env.hazards.empty());
}

TEST(ExperimentConfigTest, CustomHazards) {
  auto p = ParseExperimentText(
      "lifetime { env { hazard_layout: HAZARD_LAYOUT_CUSTOM "
      "hazards { x_min: 0.1 x_max: 0.2 y_min: -0.1 y_max: 0.1 } } }");
  ASSERT_TRUE(p.ok());
  auto x = ResolveExperiment(*p);
  ASSERT_TRUE(x.ok());
  ASSERT_EQ(x->lifetime.env.hazards.size(), 1u);
  EXPECT_EQ(x->lifetime.env.hazards[0].x_max, 0.2);
}

TEST(ExperimentConfigTest, HazardsWithoutCustomLayoutIsAnError) {
  auto p = ParseExperimentText(
      "lifetime { env { hazards { x_min: 0 x_max: 1 y_min: 0 y_max: 1 } } }");
  ASSERT_TRUE(p.ok());
  auto x = ResolveExperiment(*p);
  ASSERT_FALSE(x.ok());
  RecordCase("config file", "hazards listed without HAZARD_LAYOUT_CUSTOM",
             x.status());
  EXPECT_NE(x.status().message().find("hazard_layout"), std::string::npos);
}

TEST(ExperimentConfigTest, UnknownFieldNamesLine) {
  auto p = ParseExperimentText("name: \"x\"\nevolution {\n  populaton: 5\n}\n");
  ASSERT_FALSE(p.ok());
  RecordCase("config file", "unknown field `populaton`", p.status());
  EXPECT_NE(p.status().message().find("line 3"), std::string::npos)
      << p.status();
  EXPECT_NE(p.status().message().find("populaton"), std::string::npos);
}

TEST(ExperimentConfigTest, OutOfRangeNamesFieldAndRange) {
  auto p = ParseExperimentText("evolution { population: 1 }");
  ASSERT_TRUE(p.ok());
  auto x = ResolveExperiment(*p);
  ASSERT_FALSE(x.ok());
  RecordCase("config file", "`evolution { population: 1 }`", x.status());
  EXPECT_EQ(x.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(x.status().message().find("evolution.population"),
            std::string::npos);
  EXPECT_NE(x.status().message().find("[2, 20000]"), std::string::npos);

  for (const char* bad :
       {"lifetime { exploration_steps: 1 }", "lifetime { ppo { gamma: 1.5 } }",
        "lifetime { ppo { epochs: 0 } }", "lifetime { env { max_action: -1 } }",
        "evolution { tasks_per_genome: 17 }",
        "evolution { parent_fraction: 0 }",
        "lifetime { normalizer { epsilon: 0 } }", "keep_best_every: 0"}) {
    auto q = ParseExperimentText(bad);
    ASSERT_TRUE(q.ok()) << bad;
    auto r = ResolveExperiment(*q);
    EXPECT_FALSE(r.ok()) << bad;
    RecordCase("config file", std::string("`") + bad + "`", r.status());
  }
}

TEST(ExperimentConfigTest, PopulationIsCappedByMemoryWithAClearMessage) {
  auto p = ParseExperimentText("evolution { population: 100000 }");
  ASSERT_TRUE(p.ok());
  auto x = ResolveExperiment(*p);
  ASSERT_FALSE(x.ok());
  RecordCase("config file", "`evolution { population: 100000 }`", x.status());
  EXPECT_NE(x.status().message().find("evolution.population = 100000"),
            std::string::npos)
      << x.status();
  EXPECT_NE(x.status().message().find("GB"), std::string::npos);
  // Population 10,000 stays allowed.
  auto q = ParseExperimentText("evolution { population: 10000 }");
  ASSERT_TRUE(q.ok());
  auto y = ResolveExperiment(*q);
  ASSERT_TRUE(y.ok()) << y.status();
  EXPECT_EQ(y->ga.population, 10000);
}

TEST(ExperimentConfigTest, InitialLearningRateSharesTheWorkersRange) {
  auto p = ParseExperimentText("evolution { initial_learning_rate: 10.5 }");
  ASSERT_TRUE(p.ok());
  auto x = ResolveExperiment(*p);
  ASSERT_FALSE(x.ok());
  EXPECT_NE(x.status().message().find("[0, 10]"), std::string::npos)
      << x.status();
}

// The Adam and advantage settings reach the worker: a text config sets them,
// the wire form carries them, and a worker-side resolve gets them back. The
// expected values are typed here, not taken from the exporter.
TEST(ExperimentConfigTest, AdamAndAdvantageSettingsTravelOnTheWire) {
  auto p = ParseExperimentText(
      "lifetime { ppo { adam_beta1: 0.8 adam_beta2: 0.95 advantage_eps: "
      "0.001 } }");
  ASSERT_TRUE(p.ok()) << p.status();
  auto x = ResolveExperiment(*p);
  ASSERT_TRUE(x.ok()) << x.status();
  EXPECT_EQ(x->lifetime.ppo.adam_beta1, 0.8);
  EXPECT_EQ(x->lifetime.ppo.adam_beta2, 0.95);
  EXPECT_EQ(x->lifetime.ppo.advantage_eps, 0.001);
  const v1::LifetimeConfig wire = ExportLifetime(x->lifetime);
  EXPECT_TRUE(wire.ppo().has_adam_beta1());
  EXPECT_EQ(wire.ppo().adam_beta1(), 0.8);
  EXPECT_EQ(wire.ppo().adam_beta2(), 0.95);
  EXPECT_EQ(wire.ppo().advantage_eps(), 0.001);
  // Through bytes, as a worker receives them.
  v1::LifetimeConfig received;
  ASSERT_TRUE(received.ParseFromString(wire.SerializeAsString()));
  auto back = ResolveLifetime(received);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->ppo.adam_beta1, 0.8);
  EXPECT_EQ(back->ppo.adam_beta2, 0.95);
  EXPECT_EQ(back->ppo.advantage_eps, 0.001);
  // Unset: the documented defaults (torch Adam, ikostrikov's 1e-5).
  auto d = ResolveLifetime(v1::LifetimeConfig());
  ASSERT_TRUE(d.ok());
  EXPECT_EQ(d->ppo.adam_beta1, 0.9);
  EXPECT_EQ(d->ppo.adam_beta2, 0.999);
  EXPECT_EQ(d->ppo.advantage_eps, 1e-5);
  for (const char* bad : {"lifetime { ppo { adam_beta1: 1 } }",
                          "lifetime { ppo { adam_beta2: -0.1 } }",
                          "lifetime { ppo { advantage_eps: 0 } }"}) {
    auto q = ParseExperimentText(bad);
    ASSERT_TRUE(q.ok()) << bad;
    auto r = ResolveExperiment(*q);
    EXPECT_FALSE(r.ok()) << bad;
    RecordCase("config file", std::string("`") + bad + "`", r.status());
  }
}

TEST(ExperimentConfigTest, UnknownEnumValueIsRejected) {
  v1::ExperimentConfig p;
  p.mutable_lifetime()->set_explore_action(static_cast<v1::ActionMode>(42));
  auto x = ResolveExperiment(p);
  ASSERT_FALSE(x.ok());
  EXPECT_NE(x.status().message().find("lifetime.explore_action"),
            std::string::npos);
}

TEST(ExperimentConfigTest, VariantAndProfileSetTheirSwitches) {
  auto p = ParseExperimentText(
      "variant: VARIANT_NO_INSTINCT profile: PROFILE_AS_RUN");
  ASSERT_TRUE(p.ok());
  auto x = ResolveExperiment(*p);
  ASSERT_TRUE(x.ok());
  EXPECT_EQ(x->lifetime.explore_action, ActionMode::kHalfPolicy);
  EXPECT_EQ(x->lifetime.eval_action, ActionMode::kHalfPolicy);
  EXPECT_EQ(x->ga.init.policy_init, PolicyInit::kOrthogonal);
  EXPECT_EQ(x->ga.lr_rule, LearningRateRule::kAuthorsCode);
  // An explicit setting wins over the profile.
  auto q = ParseExperimentText(
      "profile: PROFILE_AS_RUN evolution { lr_rule: "
      "LEARNING_RATE_RULE_PAPER_TEXT }");
  auto y = ResolveExperiment(*q);
  ASSERT_TRUE(y.ok());
  EXPECT_EQ(y->ga.lr_rule, LearningRateRule::kPaperText);
}

TEST(ExperimentConfigTest, ExportedLifetimeResolvesToTheSame) {
  auto p = ParseExperimentText(
      "variant: VARIANT_NO_INSTINCT lifetime { exploration_steps: 300 ppo { "
      "epochs: 3 } "
      "env { hazard_layout: HAZARD_LAYOUT_NONE } }");
  auto x = ResolveExperiment(*p);
  ASSERT_TRUE(x.ok());
  auto back = ResolveLifetime(ExportLifetime(x->lifetime));
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->exploration_steps, 300);
  EXPECT_EQ(back->ppo.epochs, 3);
  EXPECT_TRUE(back->env.hazards.empty());
  EXPECT_EQ(back->explore_action, ActionMode::kHalfPolicy);
  EXPECT_EQ(back->env.goals.size(), 4u);
  EXPECT_EQ(ExportLifetime(*back).SerializeAsString(),
            ExportLifetime(x->lifetime).SerializeAsString());
}

}  // namespace
}  // namespace mlin

namespace mlin {
namespace {
TEST(ExperimentConfigTest, GarbageTextIsASyntaxError) {
  for (const char* bad :
       {"\x01\x02\xff garbage {{{", "evolution { population: \"many\" }",
        "seed: -1", "evolution { population: 99999999999 }"}) {
    auto p = ParseExperimentText(bad);
    EXPECT_FALSE(p.ok()) << bad;
    RecordCase("config file", std::string("syntax: `") + bad + "`", p.status());
  }
}
}  // namespace
}  // namespace mlin

namespace mlin {
namespace {

// Environments as plug-ins (SPEC §6): the oneof, its defaults, its errors.
TEST(ExperimentConfigEnvTest, PointGoalResolvesWithItsDefaultsAndLayout) {
  auto p = ParseExperimentText(
      "lifetime { env { point_goal { num_hazards: 5 damping: 0.3 } } }");
  ASSERT_TRUE(p.ok()) << p.status();
  auto x = ResolveExperiment(*p);
  ASSERT_TRUE(x.ok()) << x.status();
  EXPECT_EQ(x->lifetime.env_kind, EnvKind::kPointGoal);
  EXPECT_EQ(x->lifetime.point_goal.env.num_hazards, 5);
  EXPECT_EQ(x->lifetime.point_goal.env.damping, 0.3);
  EXPECT_EQ(x->lifetime.point_goal.env.goal_radius, 0.3);  // SPEC §6 default
  EXPECT_EQ(x->lifetime.point_goal.violation_penalty, 1.0);
  // The genome follows the environment's sizes, the noise its scale.
  EXPECT_EQ(x->ga.init.obs_dim, 36);
  EXPECT_EQ(x->ga.init.initial_sigma, 0.5);
  // Exported (what a worker receives) and resolved again: the same.
  auto back = ResolveLifetime(ExportLifetime(x->lifetime));
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->env_kind, EnvKind::kPointGoal);
  EXPECT_EQ(ExportLifetime(*back).SerializeAsString(),
            ExportLifetime(x->lifetime).SerializeAsString());
  EXPECT_FALSE(ExportLifetime(x->lifetime).env().has_hazard_layout());
}

#if MLIN_WITH_MUJOCO
TEST(ExperimentConfigEnvTest, SafetyPointGoalLevelsSwitchesAndExport) {
  auto x = ResolveExperiment(*ParseExperimentText(
      "lifetime { updates: 2 env { safety_point_goal { level: 2 "
      "new_layout_each_episode: true turn_actuator: TURN_ACTUATOR_MOTOR "
      "violation_penalty: 0.1 } } }"));
  ASSERT_TRUE(x.ok()) << x.status();
  const LifetimeConfig& l = x->lifetime;
  EXPECT_EQ(l.env_kind, EnvKind::kSafetyPointGoal);
  EXPECT_EQ(l.updates, 2);
  const SafetyPointGoalConfig& e = l.safety_point_goal.env;
  EXPECT_EQ(e.level, 2);
  EXPECT_EQ(e.hazards_num, 10);  // suite.py goal2
  EXPECT_EQ(e.vases_num, 10);
  EXPECT_EQ(e.extent, 2.0);
  EXPECT_TRUE(e.constrain_vases);
  EXPECT_TRUE(e.new_layout_each_episode);
  EXPECT_EQ(e.turn, TurnActuator::kMotor);
  EXPECT_EQ(e.num_steps, 1000);
  EXPECT_EQ(l.safety_point_goal.violation_penalty, 0.1);
  EXPECT_TRUE(l.safety_point_goal.penalty_in_reward);
  EXPECT_EQ(x->ga.init.obs_dim, 60);
  auto back = ResolveLifetime(ExportLifetime(l));
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(ExportLifetime(*back).SerializeAsString(),
            ExportLifetime(l).SerializeAsString());
  // One update is the paper's and is not written out.
  auto one = ResolveExperiment(
      *ParseExperimentText("lifetime { env { safety_point_goal { } } }"));
  ASSERT_TRUE(one.ok());
  EXPECT_EQ(one->lifetime.safety_point_goal.env.level, 1);
  EXPECT_EQ(one->lifetime.safety_point_goal.env.hazards_num, 8);
  EXPECT_FALSE(ExportLifetime(one->lifetime).has_updates());
  for (const char* bad : {
           "lifetime { env { safety_point_goal { level: 3 } } }",
           "lifetime { env { safety_point_goal { num_steps: 0 } } }",
           "lifetime { env { safety_point_goal { frameskip: 0 } } }",
           "lifetime { env { safety_point_goal { violation_penalty: -1 } } }",
           "lifetime { env { max_action: 0.2 safety_point_goal { } } }",
       }) {
    auto r = ResolveExperiment(*ParseExperimentText(bad));
    EXPECT_FALSE(r.ok()) << bad;
    EXPECT_NE(r.status().message().find("lifetime.env"), std::string::npos)
        << r.status();
    RecordCase("config file", bad, r.status());
  }
  auto uneven = ResolveExperiment(*ParseExperimentText(
      "lifetime { exploration_steps: 2000 updates: 3 env { safety_point_goal "
      "{ } } }"));
  ASSERT_FALSE(uneven.ok());
  EXPECT_NE(uneven.status().message().find("lifetime.updates"),
            std::string::npos);
  RecordCase("config file", "lifetime.updates: 3 of 2000 exploration steps",
             uneven.status());
}
#endif

TEST(ExperimentConfigEnvTest, Nav2dNestedEqualsTopLevelAndExportsAsBefore) {
  auto top = ResolveExperiment(*ParseExperimentText(
      "lifetime { env { hazard_layout: HAZARD_LAYOUT_NONE max_action: 0.05 } "
      "}"));
  auto nested = ResolveExperiment(*ParseExperimentText(
      "lifetime { env { nav2d { hazard_layout: HAZARD_LAYOUT_NONE "
      "max_action: 0.05 } } }"));
  ASSERT_TRUE(top.ok() && nested.ok());
  EXPECT_EQ(nested->lifetime.env_kind, EnvKind::kNav2d);
  // The navigation task's export keeps the top-level form, so requests and
  // checkpoints of runs from before this change are unchanged.
  const v1::LifetimeConfig e = ExportLifetime(nested->lifetime);
  EXPECT_FALSE(e.env().has_nav2d());
  EXPECT_EQ(e.SerializeAsString(),
            ExportLifetime(top->lifetime).SerializeAsString());
  EXPECT_EQ(nested->ga.init.obs_dim, 10);
  EXPECT_EQ(nested->ga.init.initial_sigma, 0.05);
}

TEST(ExperimentConfigEnvTest, ErrorsNameTheEnvironmentAndTheField) {
  auto unknown = ParseExperimentText("lifetime { env { mujoco_ant { } } }");
  ASSERT_FALSE(unknown.ok());
  EXPECT_NE(unknown.status().message().find("mujoco_ant"), std::string::npos);
  EXPECT_NE(unknown.status().message().find("nav2d, point_goal"),
            std::string::npos)
      << unknown.status();
  RecordCase("config file", "unknown environment", unknown.status());
  for (const char* bad : {
           "lifetime { env { max_action: 0.2 point_goal { } } }",
           "lifetime { env { point_goal { damping: 1.5 } } }",
           "lifetime { env { point_goal { turn_gain: 0.9 } } }",
           "lifetime { env { point_goal { num_hazards: 60 } } }",
           "lifetime { env { point_goal { min_goal_distance: 1.45 } } }",
           "lifetime { env { nav2d { max_episode_steps: 0 } } }",
       }) {
    auto p = ParseExperimentText(bad);
    ASSERT_TRUE(p.ok()) << bad;
    auto x = ResolveExperiment(*p);
    EXPECT_FALSE(x.ok()) << bad;
    EXPECT_NE(x.status().message().find("lifetime.env"), std::string::npos)
        << x.status();
    RecordCase("config file", bad, x.status());
  }
}

}  // namespace
}  // namespace mlin
