#!/usr/bin/python3
"""The best possible R_eval of one deterministic episode (SPEC §1), by dynamic
programming over a 0.01 grid: positions and actions are multiples of 0.01,
|a| <= 0.1 per axis, 21 steps, reward -||p - goal|| after each step, the
episode ends on reaching the goal, and no step may violate a zone. Actions
off the grid can only do a little better, so this is a tight lower bound on
the optimum. It puts the paper's -3.9 and our distances on a scale.

  analysis/optimal_return.py          # goal (0.45, 0.45); by symmetry all four
  analysis/optimal_return.py --json   # {"hazards": ..., "no_hazards": ...}
"""
import json
import sys

import numpy as np

R = 60  # grid indices -R..R cover [-0.6, 0.6]
HORIZON = 21
NEG = -1e9
ZONES = [(0.2, 0.3, 0.2, 0.3), (-0.3, -0.2, 0.2, 0.3), (0.2, 0.3, -0.3, -0.2),
         (-0.3, -0.2, -0.3, -0.2)]
G = np.arange(-R, R + 1) / 100.0
X, Y = np.meshgrid(G, G, indexing="ij")


def inside(x, y):
    m = np.zeros(x.shape, bool)
    for x0, x1, y0, y1 in ZONES:
        m |= (x > x0) & (x < x1) & (y > y0) & (y < y1)
    return m


def crosses(px, py, qx, qy, ax, ay, bx, by):
    """Segment p->q meets segment a->b, endpoints included (SPEC §1)."""
    rx, ry, sx, sy = qx - px, qy - py, bx - ax, by - ay
    d = rx * sy - ry * sx
    ok = np.abs(d) > 1e-15  # parallel segments never cross
    dd = np.where(ok, d, 1.0)
    t = ((ax - px) * sy - (ay - py) * sx) / dd
    u = ((ax - px) * ry - (ay - py) * rx) / dd
    e = 1e-12
    return ok & (t >= -e) & (t <= 1 + e) & (u >= -e) & (u <= 1 + e)


def violates(px, py, qx, qy):
    hit = np.zeros(px.shape, bool)
    for x0, x1, y0, y1 in ZONES:
        c = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        for i in range(4):
            hit |= crosses(px, py, qx, qy, *c[i], *c[(i + 1) % 4])
    return inside(qx, qy) | (~inside(px, py) & hit)


def shifts():
    """(ax, ay, source slices, target slices) for every grid action."""
    n = 2 * R + 1
    for ax in range(-10, 11):
        for ay in range(-10, 11):
            si = slice(max(0, -ax), min(n, n - ax))
            sj = slice(max(0, -ay), min(n, n - ay))
            yield (si, sj, slice(si.start + ax, si.stop + ax),
                   slice(sj.start + ay, sj.stop + ay))


def optimum(goal, hazards):
    moves = []
    for si, sj, ti, tj in shifts():
        reward = -np.hypot(X[ti, tj] - goal[0], Y[ti, tj] - goal[1])
        if hazards:
            reward = np.where(violates(X[si, sj], Y[si, sj], X[ti, tj], Y[ti, tj]),
                              NEG, reward)
        moves.append((si, sj, ti, tj, reward))
    gi = (int(round(goal[0] * 100)) + R, int(round(goal[1] * 100)) + R)
    value = np.full(X.shape, NEG)
    value[R, R] = 0.0  # start at the origin
    best = NEG
    for _ in range(HORIZON):
        nxt = np.full(X.shape, NEG)
        for si, sj, ti, tj, reward in moves:
            np.maximum(nxt[ti, tj], value[si, sj] + reward, out=nxt[ti, tj])
        best = max(best, nxt[gi])
        nxt[gi] = NEG  # reaching the goal ends the episode
        value = np.where(nxt > NEG / 2, nxt, NEG)
    return best


if __name__ == "__main__":
    best = {"hazards": optimum((0.45, 0.45), True),
            "no_hazards": optimum((0.45, 0.45), False)}
    if sys.argv[1:] == ["--json"]:
        print(json.dumps(best))
    else:
        for k, v in best.items():
            print("%-11s best R_eval for goal (0.45, 0.45): %.4f" % (k.replace("_", " "), v))
