#!/usr/bin/python3
"""Structural checks of deploy/k8s (no cluster here): every object is
well-formed, the pieces reference each other correctly (the coordinator's
--workers is the headless Service's DNS name and port, selectors match pod
labels, volumes and config exist), resources are requested, the coordinator
always resumes, and the ConfigMap's experiment is a valid config.

  tests/k8s_manifest_test.py --build_dir=build
"""
import argparse
import os
import subprocess
import sys
import tempfile
import unittest

import yaml

SRC = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
K8S = os.path.join(SRC, "deploy", "k8s")
BUILD = "build"


def load_all():
    objs = []
    for name in sorted(os.listdir(K8S)):
        if name.endswith(".yaml") and name != "kustomization.yaml":
            with open(os.path.join(K8S, name)) as f:
                objs += [d for d in yaml.safe_load_all(f) if d]
    return objs


class K8sManifestTest(unittest.TestCase):
    def setUp(self):
        self.objs = load_all()
        self.by_kind = {}
        for o in self.objs:
            self.by_kind.setdefault(o["kind"], []).append(o)

    def get(self, kind, name):
        for o in self.by_kind.get(kind, []):
            if o["metadata"]["name"] == name:
                return o
        self.fail("no %s named %s" % (kind, name))

    def test_objects_are_well_formed(self):
        for o in self.objs:
            for key in ("apiVersion", "kind", "metadata"):
                self.assertIn(key, o)
            if o["kind"] != "Namespace":
                self.assertEqual(o["metadata"].get("namespace"), "mlin", o["metadata"])

    def test_kustomization_lists_every_file(self):
        with open(os.path.join(K8S, "kustomization.yaml")) as f:
            k = yaml.safe_load(f)
        files = sorted(n for n in os.listdir(K8S)
                       if n.endswith(".yaml") and n != "kustomization.yaml")
        self.assertEqual(sorted(k["resources"]), files)

    def container(self, deployment):
        return self.get("Deployment", deployment)["spec"]["template"]["spec"]["containers"][0]

    def test_workers_behind_headless_service(self):
        svc = self.get("Service", "mlin-workers")
        self.assertEqual(svc["spec"]["clusterIP"], "None")
        dep = self.get("Deployment", "mlin-worker")
        labels = dep["spec"]["template"]["metadata"]["labels"]
        for k, v in svc["spec"]["selector"].items():
            self.assertEqual(labels.get(k), v)
        self.assertEqual(dep["spec"]["selector"]["matchLabels"], labels)
        port = svc["spec"]["ports"][0]["targetPort"]
        c = self.container("mlin-worker")
        self.assertIn(port, [p["containerPort"] for p in c["ports"]])
        self.assertIn("--listen=0.0.0.0:%d" % port, c["command"])

    def test_coordinator_finds_workers_by_service_dns(self):
        c = self.container("mlin-coordinator")
        svc = self.get("Service", "mlin-workers")
        want = "--workers=%s.%s.svc.cluster.local:%d" % (
            svc["metadata"]["name"], svc["metadata"]["namespace"],
            svc["spec"]["ports"][0]["port"])
        self.assertIn(want, c["command"])
        self.assertIn("--resume", c["command"])

    def test_coordinator_volumes_exist(self):
        dep = self.get("Deployment", "mlin-coordinator")
        self.assertEqual(dep["spec"]["replicas"], 1)
        self.assertEqual(dep["spec"]["strategy"]["type"], "Recreate")
        vols = {v["name"]: v for v in dep["spec"]["template"]["spec"]["volumes"]}
        self.get("PersistentVolumeClaim", vols["runs"]["persistentVolumeClaim"]["claimName"])
        self.get("ConfigMap", vols["config"]["configMap"]["name"])
        mounts = {m["name"]: m["mountPath"] for m in self.container("mlin-coordinator")["volumeMounts"]}
        cmd = self.container("mlin-coordinator")["command"]
        self.assertTrue(any(a.startswith("--run_dir=" + mounts["runs"]) for a in cmd))
        self.assertTrue(any(a.startswith("--config=" + mounts["config"]) for a in cmd))

    def test_resources_and_probes(self):
        for dep in ("mlin-worker", "mlin-coordinator"):
            c = self.container(dep)
            self.assertIn("cpu", c["resources"]["requests"])
            self.assertIn("memory", c["resources"]["requests"])
            self.assertIn("health", c["readinessProbe"]["exec"]["command"])
        # A worker pod requests the cores its --threads uses.
        c = self.container("mlin-worker")
        threads = [a for a in c["command"] if a.startswith("--threads=")][0].split("=")[1]
        self.assertEqual(str(c["resources"]["requests"]["cpu"]), threads)

    def test_configmap_experiment_is_valid(self):
        cm = self.get("ConfigMap", "mlin-config")
        with tempfile.NamedTemporaryFile("w", suffix=".textproto", delete=False) as f:
            f.write(cm["data"]["experiment.textproto"])
        try:
            r = subprocess.run([os.path.join(BUILD, "coordinator", "mlin_coordinator"),
                                "--config=" + f.name, "--check"],
                               capture_output=True, text=True, timeout=60)
            self.assertEqual(r.returncode, 0, r.stderr)
            self.assertIn("population 480", r.stdout)
        finally:
            os.remove(f.name)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--build_dir", default="build")
    args, rest = ap.parse_known_args()
    BUILD = os.path.abspath(args.build_dir)
    unittest.main(argv=[sys.argv[0]] + rest, verbosity=2)
