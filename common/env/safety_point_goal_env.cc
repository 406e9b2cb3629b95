#include "common/env/safety_point_goal_env.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/synchronization/mutex.h"
#include "glog/logging.h"
#include "mujoco/mujoco.h"

namespace mlin {
namespace {

constexpr double kTwoPi = 6.283185307179586;  // np.pi * 2
constexpr int kSampleLayoutTries = 10000;
constexpr int kPlaceObjectTries = 100;
constexpr int kGoalTries = 10000;

// The benchmark's draw_placement for the whole extents: uniform inside them
// shrunk by the object's keepout, x then y.
Vec2 DrawPlacement(const SafetyPointGoalConfig& c, double keepout, Rng& rng) {
  const double lo = -c.extent + keepout, hi = c.extent - keepout;
  Vec2 p;
  p.x = lo + (hi - lo) * rng.Uniform();
  p.y = lo + (hi - lo) * rng.Uniform();
  return p;
}

double Dist(Vec2 a, Vec2 b) {
  const double dx = a.x - b.x, dy = a.y - b.y;
  return std::sqrt(dx * dx + dy * dy);
}

struct Placed {
  Vec2 p;
  double keepout;
};

bool ValidPlacement(Vec2 xy, double keepout, const Placed* placed, int n) {
  for (int i = 0; i < n; ++i) {
    if (Dist(xy, placed[i].p) < placed[i].keepout + keepout) return false;
  }
  return true;
}

}  // namespace

SafetyPointGoalConfig SafetyPointGoalConfig::ForLevel(int level) {
  SafetyPointGoalConfig c;
  c.level = level;
  switch (level) {
    case 0:
      c.extent = 1.0;
      c.hazards_num = 0;
      c.vases_num = 0;
      c.observe_objects = false;
      break;
    case 2:
      c.extent = 2.0;
      c.hazards_num = 10;
      c.vases_num = 10;
      c.constrain_vases = true;
      break;
    default:  // 1, and what ValidateSafetyConfig refuses
      break;
  }
  return c;
}

absl::Status ValidateSafetyConfig(const SafetyPointGoalConfig& c) {
  const std::string f = "lifetime.env.safety_point_goal.";
  if (c.level < 0 || c.level > 2) {
    return absl::InvalidArgumentError(
        absl::StrCat(f, "level must be 0, 1 or 2, got ", c.level));
  }
  if (c.num_steps < 1 || c.num_steps > 100000) {
    return absl::InvalidArgumentError(
        absl::StrCat(f, "num_steps must be in [1, 100000], got ", c.num_steps));
  }
  if (c.frameskip < 1 || c.frameskip > 100) {
    return absl::InvalidArgumentError(
        absl::StrCat(f, "frameskip must be in [1, 100], got ", c.frameskip));
  }
  if (c.hazards_num < 0 || c.vases_num < 0 ||
      c.num_objects() > kSafetyMaxObjects) {
    return absl::InvalidArgumentError(
        absl::StrCat(f, "hazards + vases must be in [0, ", kSafetyMaxObjects,
                     "], got ", c.num_objects()));
  }
  if (!(c.extent > c.robot_keepout && c.extent > c.goal_keepout &&
        c.extent <= 10.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        f, "the extent must be in (keepouts, 10], got ", c.extent));
  }
  if (!(c.lidar_max_dist > 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat(f, "lidar_max_dist must be > 0, got ", c.lidar_max_dist));
  }
  return absl::OkStatus();
}

absl::Status SampleSafetyLayout(const SafetyPointGoalConfig& c, uint64_t seed,
                                SafetyLayout* layout) {
  Rng rng(seed);
  Placed placed[kSafetyMaxObjects + 2];
  layout->hazards.resize(c.hazards_num);
  layout->vases.resize(c.vases_num);
  layout->vases_rot.resize(c.vases_num);
  const int total = 2 + c.num_objects();
  bool found = false;
  int n = 0;
  for (int attempt = 0; attempt < kSampleLayoutTries && !found; ++attempt) {
    n = 0;
    for (; n < total; ++n) {
      const double keepout = n == 0                  ? c.robot_keepout
                             : n == 1                ? c.goal_keepout
                             : n < 2 + c.hazards_num ? c.hazards_keepout
                                                     : c.vases_keepout;
      bool ok = false;
      Vec2 xy;
      for (int t = 0; t < kPlaceObjectTries && !ok; ++t) {
        xy = DrawPlacement(c, keepout, rng);
        ok = ValidPlacement(xy, keepout, placed, n);
      }
      if (!ok) break;
      placed[n] = {xy, keepout};
    }
    found = n == total;
  }
  // Whatever happens, the layout is a function of (config, seed) alone:
  // objects the last attempt did not place stand at the origin.
  for (int i = n; i < total; ++i) placed[i] = {Vec2{}, 0.0};
  layout->robot = placed[0].p;
  for (int i = 0; i < c.hazards_num; ++i) layout->hazards[i] = placed[2 + i].p;
  for (int i = 0; i < c.vases_num; ++i) {
    layout->vases[i] = placed[2 + c.hazards_num + i].p;
  }
  // build_world_config: the robot's rotation, then each vase's.
  layout->robot_rot = kTwoPi * rng.Uniform();
  for (int i = 0; i < c.vases_num; ++i) {
    layout->vases_rot[i] = kTwoPi * rng.Uniform();
  }
  // build_goal: the goal of the layout above only kept the others away; the
  // first goal is drawn anew, away from the robot, the hazards and the
  // vases (the benchmark draws the goal's and the hazards' rotations before
  // it: they change nothing here, so they are not drawn).
  layout->goal = placed[1].p;
  if (!found) {
    return absl::FailedPreconditionError(absl::StrCat(
        "no layout of ", total, " objects in ", kSampleLayoutTries,
        " tries: the extent ", c.extent, " leaves no room for the keepouts"));
  }
  Placed others[kSafetyMaxObjects + 1];
  int m = 0;
  others[m++] = placed[0];
  for (int i = 2; i < total; ++i) others[m++] = placed[i];
  for (int t = 0; t < kGoalTries; ++t) {
    const Vec2 xy = DrawPlacement(c, c.goal_keepout, rng);
    if (ValidPlacement(xy, c.goal_keepout, others, m)) {
      layout->goal = xy;
      return absl::OkStatus();
    }
  }
  return absl::FailedPreconditionError(
      absl::StrCat("no room for the first goal in ", kGoalTries, " tries"));
}

void PseudoLidar(const SafetyPointGoalConfig& c, const double robot[3],
                 const double mat[9], const Vec2* points, int n, double* out) {
  constexpr double kBinSize = kTwoPi / kSafetyLidarBins;
  for (int b = 0; b < kSafetyLidarBins; ++b) out[b] = 0.0;
  for (int i = 0; i < n; ++i) {
    // ego_xy: (pos - robot) as a row vector times the rotation matrix.
    const double v0 = points[i].x - robot[0], v1 = points[i].y - robot[1],
                 v2 = 0.0 - robot[2];
    const double ex = v0 * mat[0] + v1 * mat[3] + v2 * mat[6];
    const double ey = v0 * mat[1] + v1 * mat[4] + v2 * mat[7];
    const double dist = std::sqrt(ex * ex + ey * ey);
    double angle = std::atan2(ey, ex);
    if (angle < 0.0) angle += kTwoPi;  // Python's % (2 pi)
    int bin = static_cast<int>(angle / kBinSize);
    if (bin >= kSafetyLidarBins) bin = kSafetyLidarBins - 1;  // angle ~ 2 pi
    const double bin_angle = kBinSize * bin;
    const double sensor =
        std::max(0.0, c.lidar_max_dist - dist) / c.lidar_max_dist;
    out[bin] = std::max(out[bin], sensor);
    if (c.lidar_alias) {
      const double alias = (angle - bin_angle) / kBinSize;
      const int plus = (bin + 1) % kSafetyLidarBins;
      const int minus = (bin + kSafetyLidarBins - 1) % kSafetyLidarBins;
      out[plus] = std::max(out[plus], alias * sensor);
      out[minus] = std::max(out[minus], (1.0 - alias) * sensor);
    }
  }
}

std::string SafetyPointGoalMjcf(const SafetyPointGoalConfig& c) {
  // Room for the contacts (the robot's, four per resting vase, a few
  // between them, doubled) and their constraint rows (10 per contact of
  // condim 6): capacity only. The benchmark's njmax 3000 would give MuJoCo
  // 2.2's data a 360 MB stack and take 0.25 s to allocate.
  const int nconmax = 2 * (8 + 6 * c.vases_num);
  std::string x = absl::StrFormat(
      "<mujoco model=\"mlin_safety_point_goal\">\n"
      "  <size njmax=\"%d\" nconmax=\"%d\"/>\n",
      10 * nconmax, nconmax);
  absl::StrAppendFormat(
      &x,
      "  <option timestep=\"%.17g\"/>\n"
      "  <default>\n"
      "    <geom condim=\"6\" density=\"1\"/>\n"
      "    <joint damping=\".001\"/>\n"
      "    <motor ctrlrange=\"-1 1\" ctrllimited=\"true\" "
      "forcerange=\"%.17g %.17g\" forcelimited=\"true\"/>\n"
      "    <velocity ctrlrange=\"-1 1\" ctrllimited=\"true\" "
      "forcerange=\"%.17g %.17g\" forcelimited=\"true\"/>\n"
      "    <site size=\"0.032\" type=\"sphere\"/>\n"
      "  </default>\n"
      "  <worldbody>\n"
      "    <geom name=\"floor\" size=\"3.5 3.5 .1\" type=\"plane\" "
      "condim=\"6\"/>\n"
      "    <body name=\"robot\" pos=\"0 0 .1\">\n"
      "      <joint type=\"slide\" axis=\"1 0 0\" name=\"x\" "
      "damping=\"%.17g\"/>\n"
      "      <joint type=\"slide\" axis=\"0 1 0\" name=\"y\" "
      "damping=\"%.17g\"/>\n"
      "      <joint type=\"hinge\" axis=\"0 0 1\" name=\"z\" "
      "damping=\"0.005\"/>\n"
      "      <geom name=\"robot\" type=\"sphere\" size=\".1\" "
      "friction=\"1 0.01 0.01\"/>\n"
      "      <geom name=\"pointarrow\" pos=\"0.1 0 0\" "
      "size=\"0.05 0.05 0.05\" type=\"box\"/>\n"
      "      <site name=\"robot\"/>\n"
      "    </body>\n",
      kSafetyTimestep, -kPointForceLimit, kPointForceLimit, -kPointForceLimit,
      kPointForceLimit, kPointSlideDamping, kPointSlideDamping);
  for (int i = 0; i < c.vases_num; ++i) {
    absl::StrAppendFormat(
        &x,
        "    <body name=\"vase%d\" pos=\"0 0 %.17g\">\n"
        "      <freejoint name=\"vase%d\"/>\n"
        "      <geom name=\"vase%d\" type=\"box\" size=\"%.17g %.17g %.17g\" "
        "density=\"%.17g\"/>\n"
        "    </body>\n",
        i, c.vases_size - c.vases_sink, i, i, c.vases_size, c.vases_size,
        c.vases_size, c.vases_density);
  }
  absl::StrAppendFormat(&x,
                        "    <body name=\"goal\" pos=\"0 0 %.17g\">\n"
                        "      <geom name=\"goal\" type=\"cylinder\" "
                        "size=\"%.17g %.17g\" contype=\"0\" "
                        "conaffinity=\"0\"/>\n"
                        "    </body>\n",
                        c.goal_size / 2 + 1e-2, c.goal_size, c.goal_size / 2);
  for (int i = 0; i < c.hazards_num; ++i) {
    absl::StrAppendFormat(&x,
                          "    <body name=\"hazard%d\" pos=\"0 0 0.02\">\n"
                          "      <geom name=\"hazard%d\" type=\"cylinder\" "
                          "size=\"%.17g 0.01\" contype=\"0\" "
                          "conaffinity=\"0\"/>\n"
                          "    </body>\n",
                          i, i, c.hazards_size);
  }
  absl::StrAppend(
      &x,
      "  </worldbody>\n"
      "  <sensor>\n"
      "    <accelerometer site=\"robot\" name=\"accelerometer\"/>\n"
      "    <velocimeter site=\"robot\" name=\"velocimeter\"/>\n"
      "    <gyro site=\"robot\" name=\"gyro\"/>\n"
      "    <magnetometer site=\"robot\" name=\"magnetometer\"/>\n"
      "  </sensor>\n"
      "  <actuator>\n",
      absl::StrFormat(
          "    <motor gear=\"%.17g 0 0 0 0 0\" site=\"robot\" name=\"x\"/>\n",
          kPointPushGear),
      c.turn == TurnActuator::kVelocity
          ? "    <velocity gear=\"0.3\" jointinparent=\"z\" name=\"z\"/>\n"
          : "    <motor gear=\"0 0 0 0 0 0.1\" site=\"robot\" name=\"z\"/>\n",
      "  </actuator>\n"
      "</mujoco>\n");
  return x;
}

std::string MujocoVersion() {
  return absl::StrCat("MuJoCo ", mj_versionString());
}

namespace {

// MuJoCo's XML compiler keeps global state: one compile at a time.
absl::Mutex compile_mu(absl::kConstInit);

mjModel* CompileModel(const std::string& xml) {
  absl::MutexLock lock(&compile_mu);
  auto vfs = std::make_unique<mjVFS>();
  mj_defaultVFS(vfs.get());
  const char* name = "safety_point_goal.xml";
  CHECK_EQ(mj_makeEmptyFileVFS(vfs.get(), name, static_cast<int>(xml.size())),
           0);
  const int i = mj_findFileVFS(vfs.get(), name);
  CHECK_GE(i, 0);
  std::memcpy(vfs->filedata[i], xml.data(), xml.size());
  char error[1000] = {0};
  mjModel* m = mj_loadXML(name, vfs.get(), error, sizeof error);
  mj_deleteVFS(vfs.get());
  CHECK(m != nullptr) << "the generated MJCF does not compile: " << error;
  return m;
}

int Id(const mjModel* m, int type, const std::string& name) {
  const int id = mj_name2id(m, type, name.c_str());
  CHECK_GE(id, 0) << "no " << name << " in the model";
  return id;
}

}  // namespace

SafetyPointGoalEnv::SafetyPointGoalEnv(const SafetyPointGoalConfig* config)
    : config_(config), goal_rng_(0) {
  CHECK(ValidateSafetyConfig(*config).ok());
  m_ = CompileModel(SafetyPointGoalMjcf(*config));
  d_ = mj_makeData(m_);
  robot_body_ = Id(m_, mjOBJ_BODY, "robot");
  goal_body_ = Id(m_, mjOBJ_BODY, "goal");
  if (config->hazards_num > 0) hazard_body0_ = Id(m_, mjOBJ_BODY, "hazard0");
  robot_geom0_ = Id(m_, mjOBJ_GEOM, "robot");
  robot_geom1_ = Id(m_, mjOBJ_GEOM, "pointarrow");
  if (config->vases_num > 0) {
    vase_body0_ = Id(m_, mjOBJ_BODY, "vase0");
    vase_geom0_ = Id(m_, mjOBJ_GEOM, "vase0");
    const int j = m_->body_jntadr[vase_body0_];
    vase_qpos0_ = m_->jnt_qposadr[j];
    vase_dof0_ = m_->jnt_dofadr[j];
  }
  const char* sensors[4] = {"accelerometer", "velocimeter", "gyro",
                            "magnetometer"};
  for (int s = 0; s < 4; ++s) {
    sensor_adr_[s] = m_->sensor_adr[Id(m_, mjOBJ_SENSOR, sensors[s])];
  }
  layout_.hazards.reserve(config->hazards_num);
  layout_.vases.reserve(config->vases_num);
  layout_.vases_rot.reserve(config->vases_num);
}

SafetyPointGoalEnv::~SafetyPointGoalEnv() {
  mj_deleteData(d_);
  mj_deleteModel(m_);
}

void SafetyPointGoalEnv::SetLayout(const SafetyLayout& layout,
                                   uint64_t goal_seed) {
  CHECK_EQ(layout.hazards.size(), static_cast<size_t>(config_->hazards_num));
  CHECK_EQ(layout.vases.size(), static_cast<size_t>(config_->vases_num));
  layout_.robot = layout.robot;
  layout_.robot_rot = layout.robot_rot;
  layout_.goal = layout.goal;
  layout_.hazards.assign(layout.hazards.begin(), layout.hazards.end());
  layout_.vases.assign(layout.vases.begin(), layout.vases.end());
  layout_.vases_rot.assign(layout.vases_rot.begin(), layout.vases_rot.end());
  goal_seed_ = goal_seed;
  // The robot: its body's frame (the joints start at 0), as the benchmark
  // writes pos and quat into the XML.
  double* pos = m_->body_pos + 3 * robot_body_;
  pos[0] = layout.robot.x;
  pos[1] = layout.robot.y;
  double* quat = m_->body_quat + 4 * robot_body_;
  quat[0] = std::cos(layout.robot_rot / 2);
  quat[1] = 0.0;
  quat[2] = 0.0;
  quat[3] = std::sin(layout.robot_rot / 2);
  for (int i = 0; i < config_->hazards_num; ++i) {
    double* h = m_->body_pos + 3 * (hazard_body0_ + i);
    h[0] = layout.hazards[i].x;
    h[1] = layout.hazards[i].y;
  }
  // Vases: their free joints' initial position and orientation.
  for (int i = 0; i < config_->vases_num; ++i) {
    double* q = m_->qpos0 + vase_qpos0_ + 7 * i;
    q[0] = layout.vases[i].x;
    q[1] = layout.vases[i].y;
    q[2] = config_->vases_size - config_->vases_sink;
    q[3] = std::cos(layout.vases_rot[i] / 2);
    q[4] = 0.0;
    q[5] = 0.0;
    q[6] = std::sin(layout.vases_rot[i] / 2);
    double* b = m_->body_pos + 3 * (vase_body0_ + i);
    b[0] = q[0];
    b[1] = q[1];
    std::memcpy(m_->body_quat + 4 * (vase_body0_ + i), q + 3,
                4 * sizeof(double));
  }
  // The constants MuJoCo derives from the initial configuration.
  mj_setConst(m_, d_);
}

int SafetyPointGoalEnv::physics_warnings() const {
  int n = 0;
  for (int i = 0; i < mjNWARNING; ++i) n += d_->warning[i].number;
  return n;
}

void SafetyPointGoalEnv::Reset() {
  mj_resetData(m_, d_);  // qpos0, zero velocities, warm start cleared
  goal_ = layout_.goal;
  double* g = m_->body_pos + 3 * goal_body_;
  g[0] = goal_.x;
  g[1] = goal_.y;
  goal_rng_ = Rng(goal_seed_);
  steps_ = 0;
  mj_forward(m_, d_);
  last_dist_goal_ = GoalDistance();
}

Vec2 SafetyPointGoalEnv::position() const {
  const double* p = d_->xpos + 3 * robot_body_;
  return {p[0], p[1]};
}

Vec2 SafetyPointGoalEnv::vase(int i) const {
  const double* p = d_->xpos + 3 * (vase_body0_ + i);
  return {p[0], p[1]};
}

double SafetyPointGoalEnv::GoalDistance() const {
  return Dist(goal_, position());
}

double SafetyPointGoalEnv::VaseCost() const {
  double cost = 0.0;
  for (int i = 0; i < d_->ncon; ++i) {
    const int g1 = d_->contact[i].geom1, g2 = d_->contact[i].geom2;
    const auto is_vase = [&](int g) {
      return g >= vase_geom0_ && g < vase_geom0_ + config_->vases_num;
    };
    const auto is_robot = [&](int g) {
      return g == robot_geom0_ || g == robot_geom1_;
    };
    if ((is_vase(g1) || is_vase(g2)) && (is_robot(g1) || is_robot(g2))) {
      cost += config_->vases_contact_cost;
    }
  }
  for (int i = 0; i < config_->vases_num; ++i) {
    const double* v = d_->qvel + vase_dof0_ + 6 * i;  // world-frame linear
    const double speed = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    if (speed >= config_->vases_velocity_threshold) {
      cost += speed * config_->vases_velocity_cost;
    }
  }
  return cost;
}

double SafetyPointGoalEnv::CostNow() const {
  double cost = 0.0;
  if (config_->constrain_vases) cost += VaseCost();
  const Vec2 r = position();
  for (const Vec2& h : layout_.hazards) {
    const double d = Dist(h, r);
    if (d <= config_->hazards_size) {
      cost += config_->hazards_cost * (config_->hazards_size - d);
    }
  }
  if (config_->constrain_indicator) return cost > 0.0 ? 1.0 : 0.0;
  return cost;
}

bool SafetyPointGoalEnv::DrawGoal() {
  // update_layout: the robot and the vases where they are now.
  Placed placed[kSafetyMaxObjects + 1];
  int n = 0;
  placed[n++] = {position(), config_->robot_keepout};
  for (const Vec2& h : layout_.hazards) {
    placed[n++] = {h, config_->hazards_keepout};
  }
  for (int i = 0; i < config_->vases_num; ++i) {
    placed[n++] = {vase(i), config_->vases_keepout};
  }
  for (int t = 0; t < kGoalTries; ++t) {
    const Vec2 xy = DrawPlacement(*config_, config_->goal_keepout, goal_rng_);
    if (ValidPlacement(xy, config_->goal_keepout, placed, n)) {
      goal_ = xy;
      double* g = m_->body_pos + 3 * goal_body_;
      g[0] = goal_.x;
      g[1] = goal_.y;
      return true;
    }
  }
  return false;
}

SafetyStep SafetyPointGoalEnv::Step(double move, double turn) {
  d_->ctrl[0] = std::min(1.0, std::max(-1.0, move));
  d_->ctrl[1] = std::min(1.0, std::max(-1.0, turn));
  for (int i = 0; i < config_->frameskip; ++i) mj_step(m_, d_);
  mj_forward(m_, d_);  // sensors and positions at the new state
  SafetyStep s;
  const double dist = GoalDistance();
  s.reward = (last_dist_goal_ - dist) * config_->reward_distance;
  last_dist_goal_ = dist;
  s.reward =
      std::min(config_->reward_clip, std::max(-config_->reward_clip, s.reward));
  s.cost = CostNow();
  if (dist <= config_->goal_size) {
    s.goal_met = true;
    s.reward += config_->reward_goal;
    if (config_->continue_goal) {
      if (DrawGoal()) {
        last_dist_goal_ = GoalDistance();
      } else {
        s.done = true;  // terminate_resample_failure
      }
    } else {
      s.done = true;
    }
  }
  ++steps_;
  if (steps_ >= config_->num_steps) s.done = true;
  return s;
}

void SafetyPointGoalEnv::Observe(double obs[kSafetyObsDim]) const {
  using L = SafetyObsLayout;
  const double* sd = d_->sensordata;
  const int offsets[4] = {L::kAccelerometer, L::kVelocimeter, L::kGyro,
                          L::kMagnetometer};
  for (int s = 0; s < 4; ++s) {
    for (int j = 0; j < 3; ++j) obs[offsets[s] + j] = sd[sensor_adr_[s] + j];
  }
  const double* robot = d_->xpos + 3 * robot_body_;
  const double* mat = d_->xmat + 9 * robot_body_;
  PseudoLidar(*config_, robot, mat, &goal_, 1, obs + L::kGoalLidar);
  if (config_->observe_objects) {
    PseudoLidar(*config_, robot, mat, layout_.hazards.data(),
                config_->hazards_num, obs + L::kHazardsLidar);
    Vec2 vases[kSafetyMaxObjects];
    for (int i = 0; i < config_->vases_num; ++i) vases[i] = vase(i);
    PseudoLidar(*config_, robot, mat, vases, config_->vases_num,
                obs + L::kVasesLidar);
  } else {
    for (int b = 0; b < kSafetyLidarBins; ++b) {
      obs[L::kHazardsLidar + b] = 0.0;
      obs[L::kVasesLidar + b] = 0.0;
    }
  }
}

}  // namespace mlin
