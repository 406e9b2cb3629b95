#!/usr/bin/python3
"""The coordinator scale harness (bench/coordinator_scale.py) end to end on
a tiny row: the real coordinator resumes a deep checkpoint against the stub
workers, and the row and its call trace come out whole and plausible. So
the harness behind docs/PERFORMANCE.md's figures cannot rot unnoticed (its
figures are not checked: this machine's speed is not a test).

  tests/coordinator_scale_test.py --build_dir=build
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import unittest

SRC = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BUILD = "build"


class CoordinatorScaleTest(unittest.TestCase):
    def test_tiny_row_with_trace(self):
        with tempfile.TemporaryDirectory() as tmp:
            out = os.path.join(tmp, "rows.jsonl")
            r = subprocess.run(
                [sys.executable, os.path.join(SRC, "bench", "coordinator_scale.py"),
                 "--build_dir=" + BUILD, "--workers=4", "--populations=48",
                 "--capacity=2", "--min_delay=0.02", "--trace", "--out=" + out],
                capture_output=True, text=True, timeout=300)
            self.assertEqual(r.returncode, 0, r.stdout + r.stderr)
            self.assertIn("| 4 × 2 | 48 |", r.stdout)
            with open(out) as f:
                rows = [json.loads(line) for line in f]
            self.assertEqual(len(rows), 1)
            row = rows[0]
            # 48 genomes on 8 slots: 6 rounds of 20 ms at best.
            self.assertEqual(row["rounds"], 6)
            # Any speed: a loaded machine only lowers it.
            self.assertGreater(row["ratio"], 0)
            self.assertLessEqual(row["ratio"], 1.05)
            self.assertGreater(row["cpu_us_per_genome"], 0)
            self.assertGreater(row["bytes_per_job"], 0)
            self.assertEqual([t["generation"] for t in row["trace"]], [251, 252])
            for t in row["trace"]:
                self.assertGreater(t["calls"], 0)
                # Nothing is received before it is sent, and the last answer
                # comes after the generation's rounds.
                self.assertGreaterEqual(t["last_received_ms"], t["last_send_ms"])
                self.assertGreaterEqual(t["last_answer_ms"], 6 * 20 * 0.99)
                self.assertGreaterEqual(t["receive_lag_max_ms"], 0)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--build_dir", default="build")
    args, rest = ap.parse_known_args()
    BUILD = os.path.abspath(args.build_dir)
    unittest.main(argv=[sys.argv[0]] + rest)
