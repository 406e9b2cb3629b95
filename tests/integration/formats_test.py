"""The files a run writes for other tools: TensorBoard event files
(--tensorboard_dir) read back through python/mlin's own TFRecord reader
(both CRC-32Cs checked) and equal to metrics.jsonl.

  tests/integration/formats_test.py --build_dir=build [unittest args]
"""
import os
import struct
import subprocess

import cluster
from cluster import TIMEOUT, ClusterTest, binary, raw_metrics
from mlin.tfrecord import read_events


class FormatsTest(ClusterTest):
    def test_tensorboard_events_match_metrics(self):
        # --tensorboard_dir: TFRecord framing with both CRC-32Cs checked by
        # an independent reader (python/mlin/tfrecord.py, its own unit tests
        # in python/tests), the Event/Summary fields decoded, and
        # every scalar equal to metrics.jsonl's value rounded to float32.
        tb = os.path.join(self.tmp, "tb")
        run_dir = self.run_to_end("tiny", extra=["--tensorboard_dir=" + tb])
        self.assert_same_run("tiny", run_dir)
        files = os.listdir(tb)
        self.assertEqual(len(files), 1, files)
        self.assertTrue(files[0].startswith("events.out.tfevents."), files)
        events = read_events(os.path.join(tb, files[0]))
        self.assertEqual(events[0].file_version, "brain.Event:2")
        scalars = events[1:]
        rows = raw_metrics(run_dir)
        self.assertEqual([e.step for e in scalars], [r["generation"] for r in rows])
        f32 = lambda x: struct.unpack("<f", struct.pack("<f", x))[0]
        for e, r in zip(scalars, rows):
            v = e.scalars
            for tag, key in (("fitness/best", "best"), ("fitness/mean", "mean"),
                             ("fitness/median", "median"), ("fitness/sd", "sd"),
                             ("best/violations", "best_violations"),
                             ("best/distance_fitness", "best_eval_return"),
                             ("ga/sigma_m", "sigma_m"), ("ga/lr_best", "lr_best"),
                             ("run/evaluations", "evaluations")):
                self.assertEqual(v[tag], f32(r[key]), (tag, r["generation"]))
        # A bad directory is refused by name.
        blocker = os.path.join(self.tmp, "file")
        open(blocker, "w").close()
        r = subprocess.run([binary("mlin_coordinator"), "--config=" + self.config("tiny"),
                            "--run_dir=" + os.path.join(self.tmp, "run_tb_bad"),
                            "--listen=127.0.0.1:0", "--http_listen=", "--linger_s=0",
                            "--tensorboard_dir=" + blocker + "/x"],
                           capture_output=True, text=True, timeout=TIMEOUT)
        self.assertNotEqual(r.returncode, 0)
        self.assertIn("--tensorboard_dir=" + blocker + "/x", r.stderr)


if __name__ == "__main__":
    cluster.main()
