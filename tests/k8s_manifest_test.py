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
import shutil
import subprocess
import sys
import tempfile
import time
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


def flag(args, name):
    """The value of --name=V in a command (the test fails if absent)."""
    vals = [a.split("=", 1)[1] for a in args if a.startswith(name + "=")]
    if len(vals) != 1:
        raise AssertionError("%s appears %d times in %s" % (name, len(vals), args))
    return vals[0]


def strategic_merge(base, patch):
    """kubectl's strategic merge for what deploy/k8s-mtls patches: maps merge,
    a null deletes, lists of named maps (containers, volumes, volumeMounts)
    merge by name, other lists are replaced."""
    import copy
    if isinstance(base, dict) and isinstance(patch, dict):
        out = copy.deepcopy(base)
        for k, v in patch.items():
            if v is None:
                out.pop(k, None)
            elif k in out:
                out[k] = strategic_merge(out[k], v)
            else:
                out[k] = copy.deepcopy(v)
        return out
    if isinstance(base, list) and isinstance(patch, list) and patch and \
            all(isinstance(x, dict) and "name" in x for x in base + patch):
        out = [copy.deepcopy(x) for x in base]
        for item in patch:
            for i, x in enumerate(out):
                if x["name"] == item["name"]:
                    out[i] = strategic_merge(x, item)
                    break
            else:
                out.append(copy.deepcopy(item))
        return out
    return copy.deepcopy(patch)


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
        for dep, probes in (("mlin-worker", ("readinessProbe", "livenessProbe")),
                            ("mlin-coordinator",
                             ("startupProbe", "readinessProbe", "livenessProbe"))):
            c = self.container(dep)
            self.assertIn("cpu", c["resources"]["requests"])
            self.assertIn("memory", c["resources"]["requests"])
            grpc_port = [p["containerPort"] for p in c["ports"] if p["name"] == "grpc"][0]
            listen = flag(c["command"], "--listen")
            self.assertEqual(int(listen.rsplit(":", 1)[1]), grpc_port)
            # The kubelet's native gRPC probe (plaintext base) on the gRPC
            # port, whose server runs the standard health service.
            for name in probes:
                self.assertEqual(c[name], dict(c[name], grpc={"port": grpc_port}),
                                 (dep, name))
                self.assertNotIn("exec", c[name], (dep, name))
        # A worker pod requests the cores its --threads uses.
        c = self.container("mlin-worker")
        threads = [a for a in c["command"] if a.startswith("--threads=")][0].split("=")[1]
        self.assertEqual(str(c["resources"]["requests"]["cpu"]), threads)
        # The startup probe outlasts the coordinator's wait for its workers.
        c = self.container("mlin-coordinator")
        sp = c["startupProbe"]
        self.assertGreaterEqual(sp["periodSeconds"] * sp["failureThreshold"],
                                float(flag(c["command"], "--startup_resolve_s")))

    def test_prometheus_scrapes_the_http_port(self):
        for dep in ("mlin-worker", "mlin-coordinator"):
            d = self.get("Deployment", dep)
            ann = d["spec"]["template"]["metadata"]["annotations"]
            c = self.container(dep)
            http_port = [p["containerPort"] for p in c["ports"] if p["name"] == "http"][0]
            self.assertEqual(ann["prometheus.io/scrape"], "true")
            self.assertEqual(ann["prometheus.io/path"], "/metrics")
            self.assertEqual(int(ann["prometheus.io/port"]), http_port)
            self.assertEqual(flag(c["command"], "--http_listen"), "0.0.0.0:%d" % http_port)

    def test_mtls_overlay_uses_exec_probes_and_the_secret(self):
        overlay = os.path.join(SRC, "deploy", "k8s-mtls")
        with open(os.path.join(overlay, "kustomization.yaml")) as f:
            k = yaml.safe_load(f)
        self.assertEqual(k["resources"], ["../k8s"])
        rendered = {}
        kubectl = shutil.which("kubectl")
        if kubectl:  # the real merge, offline
            r = subprocess.run([kubectl, "kustomize", overlay], capture_output=True,
                               text=True, timeout=60)
            self.assertEqual(r.returncode, 0, r.stderr)
            rendered = {d["metadata"]["name"]: d for d in yaml.safe_load_all(r.stdout)
                        if d and d["kind"] == "Deployment"}
        merges = []
        for patch in k["patches"]:
            with open(os.path.join(overlay, patch["path"])) as f:
                p = yaml.safe_load(f)
            base = self.get("Deployment", p["metadata"]["name"])
            merges.append((base, strategic_merge(base, p)))
            if kubectl:
                merges.append((base, rendered[p["metadata"]["name"]]))
        self.assertEqual(len(merges), 4 if kubectl else 2)
        for base, merged in merges:
            spec = merged["spec"]["template"]["spec"]
            c = spec["containers"][0]
            base_c = base["spec"]["template"]["spec"]["containers"][0]
            # Every base argument kept, the three TLS flags added.
            self.assertEqual([a for a in c["command"] if not a.startswith("--tls_")],
                             base_c["command"])
            certs = {flag(c["command"], f) for f in ("--tls_cert", "--tls_key", "--tls_ca")}
            mount = [m for m in c["volumeMounts"] if m["name"] == "tls"][0]["mountPath"]
            self.assertTrue(all(x.startswith(mount + "/") for x in certs), certs)
            vol = [v for v in spec["volumes"] if v["name"] == "tls"][0]
            self.assertEqual(vol["secret"]["secretName"], "mlin-tls")
            for name in ("startupProbe", "readinessProbe", "livenessProbe"):
                if name not in base_c:
                    continue
                probe = c[name]
                self.assertNotIn("grpc", probe, name)
                cmd = probe["exec"]["command"]
                self.assertEqual(cmd[0], "mlinctl")
                self.assertEqual(cmd[-1], "health")
                self.assertEqual({flag(cmd, f) for f in ("--tls_cert", "--tls_key", "--tls_ca")},
                                 certs)
                # The base's timing is kept.
                for key in ("periodSeconds", "failureThreshold"):
                    if key in base_c[name]:
                        self.assertEqual(probe[key], base_c[name][key])
                # The probe outlives mlinctl's own deadline (the kubelet's
                # default timeout is 1 s).
                self.assertGreater(probe["timeoutSeconds"], float(flag(cmd, "--timeout_s")))
            # The non-root user reads the mounted key: the pod's fsGroup owns
            # the Secret's files (mode 0440).
            self.assertEqual(spec["securityContext"]["fsGroup"],
                             spec["securityContext"]["runAsUser"])
            self.assertEqual(vol["secret"]["defaultMode"], 0o440)

    def test_service_overlay_serves_runs_on_the_same_workers(self):
        overlay = os.path.join(SRC, "deploy", "k8s-service")
        with open(os.path.join(overlay, "kustomization.yaml")) as f:
            k = yaml.safe_load(f)
        self.assertEqual(k["resources"], ["../k8s"])
        merges = []
        for patch in k["patches"]:
            with open(os.path.join(overlay, patch["path"])) as f:
                p = yaml.safe_load(f)
            base = self.get("Deployment", p["metadata"]["name"])
            merges.append((base, strategic_merge(base, p)))
        kubectl = shutil.which("kubectl")
        if kubectl:
            r = subprocess.run([kubectl, "kustomize", overlay], capture_output=True,
                               text=True, timeout=60)
            self.assertEqual(r.returncode, 0, r.stderr)
            for d in yaml.safe_load_all(r.stdout):
                if d and d["kind"] == "Deployment" and d["metadata"]["name"] == "mlin-coordinator":
                    merges.append((merges[0][0], d))
        for base, merged in merges:
            c = merged["spec"]["template"]["spec"]["containers"][0]
            base_c = base["spec"]["template"]["spec"]["containers"][0]
            cmd = c["command"]
            self.assertIn("--serve", cmd)
            for single in ("--config", "--run_dir", "--resume", "--linger_s"):
                self.assertFalse(any(a == single or a.startswith(single + "=") for a in cmd),
                                 single)
            # The runs root is on the run volume; the workers are the base's.
            mount = [m for m in c["volumeMounts"] if m["name"] == "runs"][0]["mountPath"]
            self.assertTrue(flag(cmd, "--runs_root").startswith(mount + "/"))
            self.assertEqual(flag(cmd, "--workers"), flag(base_c["command"], "--workers"))
            self.assertEqual(flag(cmd, "--listen"), flag(base_c["command"], "--listen"))
            self.assertEqual(flag(cmd, "--http_listen"), flag(base_c["command"], "--http_listen"))
            # Probes, resources and the volume stay the base's.
            for key in ("resources", "startupProbe", "readinessProbe", "livenessProbe"):
                if key in base_c:
                    self.assertEqual(c[key], base_c[key], key)
        # The flags are the binary's: the service starts on them, with the
        # addresses and the root moved to this machine's loopback and a temp
        # dir (its flags are validated before it serves).
        binary = os.path.join(BUILD, "coordinator", "mlin_coordinator")
        if not os.path.exists(binary):
            return
        tmp = tempfile.mkdtemp(prefix="mlin_k8s_")
        local = {"--runs_root": os.path.join(tmp, "root"), "--workers": "127.0.0.1:1",
                 "--listen": "127.0.0.1:0", "--http_listen": "", "--startup_resolve_s": "5"}
        args = [a if a.split("=", 1)[0] not in local else
                "%s=%s" % (a.split("=", 1)[0], local[a.split("=", 1)[0]])
                for a in merges[0][1]["spec"]["template"]["spec"]["containers"][0]["command"][1:]]
        pf = os.path.join(tmp, "port")
        p = subprocess.Popen([binary] + args + ["--port_file=" + pf],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 60
            while not os.path.exists(pf) and p.poll() is None and time.monotonic() < deadline:
                time.sleep(0.05)
            self.assertIsNone(p.poll(), "the service refused the overlay's flags")
            self.assertTrue(os.path.exists(pf), "the service did not start")
        finally:
            p.kill()
            err = p.communicate(timeout=30)[1]
            shutil.rmtree(tmp, ignore_errors=True)
        self.assertNotIn("out of range", err)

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
