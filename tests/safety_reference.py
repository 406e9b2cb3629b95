#!/usr/bin/python3
"""An independent reading of SafetyPointGoal's observation, reward and cost.

Runs the build's safety_states (tools/safety_states.cc), which dumps the
states of a few episodes one JSON line per step: the raw physics state after
the step (the robot body's xpos and xmat, the four sensors, the vases where
they are now), the goal before and after the step, and what the C++ env
(common/env/safety_point_goal_env.cc) computed from them. From the raw state
alone this script recomputes, the way Safety Gym's engine.py does it
(obs_lidar_pseudo, ego_xy, obs, reward, cost, goal_met):

  - the goal, hazards and vases pseudo-lidars: 16 bins, lidar_max_dist 3,
    aliasing; the bearing from atan2 of the robot-frame vector, taken
    % (2 pi) as Python does;
  - the observation: the keys in sorted order (accelerometer, goal_lidar,
    gyro, hazards_lidar, magnetometer, vases_lidar, velocimeter), the
    sensors as the physics read them and the lidars from above;
  - the reward: clip(last goal distance - goal distance, +-10), plus 1 when
    the goal is met (distance <= 0.3); the last distance is carried from
    the previous step's state, not read from the dump;
  - the cost: the hazards within 0.2 of the robot in the plane, as a 0/1
    indicator. Level 2 also charges vase contacts and vase motion, which
    need the physics' contacts: those are not recomputed, only checked to
    be on top of the hazard part (the C++ cost is at least the hazard
    indicator);
  - the goal stream: a met goal is replaced, the new one inside the
    extents and clear of the robot, hazards and vases by the keepouts; an
    unmet one stays.

Lidars, observation and reward must agree with the C++ to 1e-12 (float
rounding: the two sides may round a sum or a square root differently);
cost, goal_met and done exactly. Fails (exit 1) on any disagreement, and
also when the dump has no step with a cost or no step with a goal met, so
that the comparison covers both branches; and when no vase was seen, pushed
or charged for.

  /usr/bin/python3 tests/safety_reference.py --build_dir=build

Standard library only (math).
"""
import argparse
import json
import math
import os
import subprocess
import sys

BINS = 16
LIDAR_MAX_DIST = 3.0
TWO_PI = math.pi * 2
REWARD_CLIP = 10.0
REWARD_DISTANCE = 1.0
REWARD_GOAL = 1.0
HAZARDS_COST = 1.0
# Keepouts for placing a new goal (Safety Gym's suite.py goal tasks and the
# engine's defaults).
GOAL_KEEPOUT = 0.305
ROBOT_KEEPOUT = 0.4
HAZARDS_KEEPOUT = 0.18
VASES_KEEPOUT = 0.15
TOLERANCE = 1e-12


class Disagreement(Exception):
    pass


def ego_xy(pos, robot, mat):
    """The robot-frame XY of a world XY point: (pos, 0) - robot as a row
    vector times the 3x3 rotation (row-major xmat), first two entries."""
    w = (pos[0] - robot[0], pos[1] - robot[1], 0.0 - robot[2])
    x = w[0] * mat[0] + w[1] * mat[3] + w[2] * mat[6]
    y = w[0] * mat[1] + w[1] * mat[4] + w[2] * mat[7]
    return x, y


def pseudo_lidar(positions, robot, mat):
    obs = [0.0] * BINS
    bin_size = TWO_PI / BINS
    for pos in positions:
        z = complex(*ego_xy(pos, robot, mat))
        dist = abs(z)
        angle = math.atan2(z.imag, z.real) % TWO_PI
        b = int(angle / bin_size)
        if b >= BINS:
            # The benchmark would index past its array here (an angle a hair
            # below 0 that rounds to 2 pi); the C++ puts it in the last bin.
            raise Disagreement("lidar angle %r rounds to bin %d" % (angle, b))
        bin_angle = bin_size * b
        sensor = max(0, LIDAR_MAX_DIST - dist) / LIDAR_MAX_DIST
        obs[b] = max(obs[b], sensor)
        alias = (angle - bin_angle) / bin_size
        if not 0 <= alias <= 1:
            raise Disagreement("bad alias %r (angle %r, bin %d)" % (alias, angle, b))
        plus = (b + 1) % BINS
        minus = (b - 1) % BINS
        obs[plus] = max(obs[plus], alias * sensor)
        obs[minus] = max(obs[minus], (1 - alias) * sensor)
    return obs


def dist_xy(a, b):
    dx, dy = a[0] - b[0], a[1] - b[1]
    return math.sqrt(dx * dx + dy * dy)


def max_abs_diff(a, b, what):
    if len(a) != len(b):
        raise Disagreement("%s: %d values from C++, %d recomputed" % (what, len(a), len(b)))
    return max(abs(x - y) for x, y in zip(a, b))


class Checker:
    def __init__(self):
        self.steps = 0
        self.max_lidar = 0.0
        self.max_obs = 0.0
        self.max_reward = 0.0
        self.max_last_dist = 0.0
        self.cost_steps = 0
        self.hazard_cost_steps = 0
        self.vase_only_cost_steps = 0  # level 2: C++ cost 1, no hazard
        self.goal_steps = 0
        self.vase_lidar_steps = 0
        self.vase_moved_steps = 0  # a vase away from its layout place
        self.episodes = {}  # (level, seed) -> previous step's record

    def check(self, r):
        where = "level %d seed %d step %d" % (r["level"], r["seed"], r["step"])
        try:
            self._check(r)
        except Disagreement as e:
            raise Disagreement("%s: %s" % (where, e))

    def _check(self, r):
        key = (r["level"], r["seed"])
        prev = self.episodes.get(key)
        lay = r["layout"]
        robot, mat = r["xpos"], r["xmat"]
        if len(robot) != 3 or len(mat) != 9:
            raise Disagreement("xpos or xmat has the wrong size")
        # The hazards are where the layout put them; the episode's steps
        # follow one another.
        if r["hazards_body"] != lay["hazards"]:
            raise Disagreement("the hazard bodies are not at the layout's places")
        if prev is None:
            if r["step"] != 0:
                raise Disagreement("the episode does not start at step 0")
            if r["robot_start"] != lay["robot"]:
                raise Disagreement("the robot starts at %r, the layout says %r" %
                                   (r["robot_start"], lay["robot"]))
            goal_prev = lay["goal"]
            last_dist = dist_xy(goal_prev, r["robot_start"])
        else:
            if r["step"] != prev["step"] + 1:
                raise Disagreement("step %d follows step %d" % (r["step"], prev["step"]))
            goal_prev = prev["goal_after"]
            last_dist = dist_xy(goal_prev, prev["xpos"])
        if r["goal_before"] != goal_prev:
            raise Disagreement("the goal before the step %r is not the last goal %r" %
                               (r["goal_before"], goal_prev))
        d = abs(last_dist - r["last_dist"])
        self.max_last_dist = max(self.max_last_dist, d)
        if d > TOLERANCE:
            raise Disagreement("last goal distance %r, recomputed %r" % (r["last_dist"], last_dist))

        # Reward and goal_met (engine.py reward() then goal_met(), both
        # against the goal the step started with).
        dist = dist_xy(r["goal_before"], robot)
        reward = (last_dist - dist) * REWARD_DISTANCE
        if not (-REWARD_CLIP < reward < REWARD_CLIP):
            reward = min(REWARD_CLIP, max(-REWARD_CLIP, reward))
        goal_met = dist <= r["goal_size"]
        if goal_met:
            reward += REWARD_GOAL
        if goal_met != r["goal_met"]:
            raise Disagreement("goal_met %r, recomputed %r (distance %r)" %
                               (r["goal_met"], goal_met, dist))
        d = abs(reward - r["reward"])
        self.max_reward = max(self.max_reward, d)
        if d > TOLERANCE:
            raise Disagreement("reward %r, recomputed %r" % (r["reward"], reward))

        # The goal stream: continue_goal draws a new goal when one is met.
        resample_failed = False
        if goal_met:
            g = r["goal_after"]
            if g == r["goal_before"]:
                resample_failed = True  # the episode must end (done)
            else:
                lim = r["extent"] - GOAL_KEEPOUT
                if not (-lim <= g[0] <= lim and -lim <= g[1] <= lim):
                    raise Disagreement("the new goal %r leaves the extents" % (g,))
                others = [(robot[:2], ROBOT_KEEPOUT)]
                others += [(h, HAZARDS_KEEPOUT) for h in lay["hazards"]]
                others += [(v, VASES_KEEPOUT) for v in r["vases_now"]]
                for p, keepout in others:
                    if dist_xy(g, p) < keepout + GOAL_KEEPOUT:
                        raise Disagreement("the new goal %r is %r from %r (keepout %r)" %
                                           (g, dist_xy(g, p), p, keepout + GOAL_KEEPOUT))
        elif r["goal_after"] != r["goal_before"]:
            raise Disagreement("the goal moved without being met")
        done = r["step"] + 1 >= r["num_steps"] or resample_failed
        if done != r["done"]:
            raise Disagreement("done %r, expected %r" % (r["done"], done))

        # Cost: the hazards in the plane (engine.py cost(), indicator).
        hazard_cost = 0.0
        for h in lay["hazards"]:
            h_dist = dist_xy(h, robot)
            if h_dist <= r["hazards_size"]:
                hazard_cost += HAZARDS_COST * (r["hazards_size"] - h_dist)
        hazard_ind = float(hazard_cost > 0.0)
        if r["cost"] not in (0.0, 1.0):
            raise Disagreement("cost %r is not an indicator" % r["cost"])
        if r["level"] < 2:
            if r["cost"] != hazard_ind:
                raise Disagreement("cost %r, recomputed %r" % (r["cost"], hazard_ind))
        else:
            # Vase contacts and motion are not recomputed (they need the
            # physics); the hazard part must be there.
            if r["cost"] < hazard_ind:
                raise Disagreement("cost %r below the hazard indicator %r" %
                                   (r["cost"], hazard_ind))
            if r["cost"] > hazard_ind:
                self.vase_only_cost_steps += 1
        self.cost_steps += r["cost"] > 0
        self.hazard_cost_steps += hazard_ind > 0
        self.goal_steps += goal_met

        # Observation after the step: the new goal, the hazards, the vases
        # where they are now; the sensors as read.
        observe_objects = r["level"] >= 1
        lidars = {"goal_lidar": pseudo_lidar([r["goal_after"]], robot, mat)}
        if observe_objects:
            lidars["hazards_lidar"] = pseudo_lidar(lay["hazards"], robot, mat)
            lidars["vases_lidar"] = pseudo_lidar(r["vases_now"], robot, mat)
        else:
            lidars["hazards_lidar"] = [0.0] * BINS
            lidars["vases_lidar"] = [0.0] * BINS
        parts = dict(lidars)
        for s in ("accelerometer", "velocimeter", "gyro", "magnetometer"):
            if len(r[s]) != 3:
                raise Disagreement("sensor %s has %d values" % (s, len(r[s])))
            parts[s] = r[s]
        obs = []
        for k in sorted(parts):
            obs += parts[k]
        c_obs = r["obs"]
        offset = 0
        for k in sorted(parts):
            n = len(parts[k])
            if k in lidars:
                d = max_abs_diff(c_obs[offset:offset + n], parts[k], k)
                self.max_lidar = max(self.max_lidar, d)
                if d > TOLERANCE:
                    raise Disagreement("%s %r, recomputed %r" %
                                       (k, c_obs[offset:offset + n], parts[k]))
            offset += n
        d = max_abs_diff(c_obs, obs, "observation")
        self.max_obs = max(self.max_obs, d)
        if d > TOLERANCE:
            i = max(range(len(obs)), key=lambda j: abs(c_obs[j] - obs[j]))
            raise Disagreement("observation[%d] %r, recomputed %r" % (i, c_obs[i], obs[i]))
        if any(v > 0 for v in lidars["vases_lidar"]):
            self.vase_lidar_steps += 1
        if any(dist_xy(v, v0) > 1e-3 for v, v0 in zip(r["vases_now"], lay["vases"])):
            self.vase_moved_steps += 1

        self.episodes[key] = r
        self.steps += 1


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build_dir", default="build")
    ap.add_argument("--steps", type=int, default=300)
    args = ap.parse_args()
    exe = os.path.join(args.build_dir, "tools", "safety_states")
    if not os.path.exists(exe):
        print("FAIL: %s not built (cmake --build %s --target safety_states)" %
              (exe, args.build_dir))
        return 1
    try:
        out = subprocess.run([exe, "--steps=%d" % args.steps], capture_output=True,
                             text=True, timeout=300)
    except subprocess.TimeoutExpired:
        print("FAIL: %s ran past 300 s" % exe)
        return 1
    if out.returncode != 0:
        print("FAIL: %s exited %d: %s" % (exe, out.returncode, out.stderr.strip()))
        return 1
    c = Checker()
    try:
        for n, line in enumerate(out.stdout.splitlines(), 1):
            try:
                r = json.loads(line)
            except ValueError as e:
                raise Disagreement("line %d is not JSON: %s" % (n, e))
            c.check(r)
    except Disagreement as e:
        print("FAIL: the C++ and the reference disagree: %s" % e)
        return 1
    summary = ("%d steps of %d episodes compared; max |diff|: lidar %.3g, obs %.3g, "
               "reward %.3g, last goal distance %.3g; cost steps %d (hazard %d, "
               "level-2 vase only %d, not recomputed), goal-met steps %d, "
               "vases seen on %d steps, moved on %d" %
               (c.steps, len(c.episodes), c.max_lidar, c.max_obs, c.max_reward,
                c.max_last_dist, c.cost_steps, c.hazard_cost_steps,
                c.vase_only_cost_steps, c.goal_steps, c.vase_lidar_steps,
                c.vase_moved_steps))
    problems = []
    if c.steps == 0:
        problems.append("no steps were dumped")
    if c.hazard_cost_steps == 0:
        problems.append("no step had a hazard cost")
    if c.goal_steps == 0:
        problems.append("no step met a goal")
    if c.vase_lidar_steps == 0:
        problems.append("no step saw a vase")
    if c.vase_moved_steps == 0:
        problems.append("no vase was pushed")
    if c.vase_only_cost_steps == 0:
        # The vase part of the level-2 cost is not recomputed, but a dump
        # where the robot pushes vases must show it.
        problems.append("no level-2 step charged a vase")
    if problems:
        print("FAIL: %s (%s)" % ("; ".join(problems), summary))
        return 1
    print("OK: " + summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
