#!/usr/bin/python3
"""analysis/stats.py: the interquartile mean and the stratified bootstrap
(rliable's recipe) on cases whose answers are known."""
import os
import sys
import unittest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                "analysis"))
import numpy as np  # noqa: E402

import stats  # noqa: E402


class StatsTest(unittest.TestCase):
    def test_trim_mean_matches_scipys_definition(self):
        # n = 8: int(0.25 * 8) = 2 cut from each end -> mean of 3, 4, 5, 6.
        self.assertEqual(stats.trim_mean([8, 1, 7, 2, 6, 3, 5, 4]), 4.5)
        # n = 5: 1 cut from each end -> mean of the middle three.
        self.assertEqual(stats.trim_mean([100, 1, 2, 3, -100]), 2.0)
        # n = 3: nothing cut.
        self.assertEqual(stats.trim_mean([1, 2, 9]), 4.0)
        # An outlier moves the mean, not the IQM.
        x = np.array([1.0, 2, 3, 4, 5, 6, 7, 1000])
        self.assertLess(stats.iqm(x), 6)
        self.assertGreater(stats.mean(x), 100)

    def test_constant_scores_have_a_zero_width_interval(self):
        s = np.full((5, 4), -3.25)
        lo, hi = stats.stratified_bootstrap_ci(s, stats.iqm, reps=200)
        self.assertEqual((lo, hi), (-3.25, -3.25))

    def test_interval_contains_the_estimate_and_narrows_with_runs(self):
        rng = np.random.default_rng(1)
        few = rng.normal(0, 1, size=(5, 4))
        many = rng.normal(0, 1, size=(80, 4))
        lo, hi = stats.stratified_bootstrap_ci(few, stats.mean, reps=1000)
        self.assertLessEqual(lo, stats.mean(few))
        self.assertGreaterEqual(hi, stats.mean(few))
        lo2, hi2 = stats.stratified_bootstrap_ci(many, stats.mean, reps=1000)
        self.assertLess(hi2 - lo2, hi - lo)

    def test_resampling_is_stratified_by_task(self):
        # Each task's column is constant over runs but differs between tasks:
        # a stratified resample keeps every task's value, so the mean never
        # moves. (Pooling runs across tasks would move it.)
        s = np.tile(np.array([[0.0, 10.0, 20.0, 30.0]]), (5, 1))
        self.assertEqual(stats.stratified_bootstrap_ci(s, stats.mean, reps=300), (15.0, 15.0))

    def test_seeded_and_reproducible(self):
        s = np.random.default_rng(2).normal(size=(5, 4))
        self.assertEqual(stats.stratified_bootstrap_ci(s, stats.iqm, seed=3),
                         stats.stratified_bootstrap_ci(s, stats.iqm, seed=3))

    def test_scores_from_adapt_groups_lifetimes_by_task(self):
        row = {"per_seed": [{"distance": [1, 2, 3, 4, 5, 6, 7, 8], "violations": [0, 1, 0, 1, 2, 3, 2, 3]},
                            {"distance": [3, 4, 5, 6, 7, 8, 9, 10], "violations": [0] * 8}]}
        d, v = stats.scores_from_adapt(row)
        self.assertEqual(d, [4.0, 5.0, 6.0, 7.0])  # task 0: 1, 5, 3, 7
        self.assertEqual(v, [0.5, 1.0, 0.5, 1.0])


if __name__ == "__main__":
    unittest.main()
