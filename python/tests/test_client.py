"""The Python client against a live coordinator (python3-pytest).

    MLIN_BUILD_DIR=build /usr/bin/python3 -m pytest -q python/tests

Starts a short run on local threads (tests/data/slow.textproto), watches it to
the end, fetches the champion and reads the run dir. Every wait is bounded.
"""
import json
import os
import shutil
import subprocess
import sys
import tempfile

import numpy as np
import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, os.path.join(ROOT, "python"))  # straight from the tree
sys.dont_write_bytecode = True

import mlin  # noqa: E402
from mlin import genome as mg  # noqa: E402
from mlin import testing  # noqa: E402

BUILD = os.path.abspath(os.environ.get("MLIN_BUILD_DIR", os.path.join(ROOT, "build")))
TIMEOUT = 120


def wait_for(pred, what, timeout=TIMEOUT):
    return testing.wait_for(pred, what, timeout)


@pytest.fixture(scope="module")
def run():
    tmp = tempfile.mkdtemp(prefix="mlin_py_")
    run_dir = os.path.join(tmp, "run")
    pf = os.path.join(tmp, "port")
    log = open(os.path.join(tmp, "coordinator.log"), "w")
    p = subprocess.Popen(
        [os.path.join(BUILD, "coordinator", "mlin_coordinator"),
         "--config=" + os.path.join(ROOT, "tests", "data", "slow.textproto"),
         "--run_dir=" + run_dir, "--listen=127.0.0.1:0", "--port_file=" + pf,
         # It serves until the tests end (killed below), so no call races
         # the end of a linger.
         "--http_listen=", "--linger_s=3600", "--threads=1"],
        stdout=subprocess.DEVNULL, stderr=log)

    def port():
        if p.poll() is not None:
            raise AssertionError("the coordinator exited: %s" % p.returncode)
        if os.path.exists(pf):
            t = open(pf).read().strip()
            return int(t) if t else None
    address = "127.0.0.1:%d" % wait_for(port, "the coordinator's port")
    yield address, run_dir, p
    p.kill()
    p.wait(timeout=30)
    log.close()


def test_status_watch_champion_and_run_dir(run):
    address, run_dir, proc = run
    with mlin.Client(address) as c:
        s = c.status()
        assert s.run_name == "slow"
        assert s.generations_total == 8
        assert s.population == 8
        seen = []
        for st in c.watch(max_seconds=TIMEOUT):
            seen.append(st)
        assert seen, "watch yielded nothing"
        assert seen[-1].state == mlin.client.service_pb2.RUN_STATE_FINISHED
        gens = [x.last.generation for x in seen if x.HasField("last")]
        assert gens == sorted(gens) and gens[-1] == 7
        champ = c.champion()
        with open(os.path.join(run_dir, "champion.mlg"), "rb") as f:
            assert champ.genome == f.read()
        assert champ.generation == 7
        rows = mlin.read_run(run_dir)
        assert len(rows) == 8
        assert [r["generation"] for r in rows] == list(range(8))
        assert champ.fitness == rows[-1]["best"]
        assert rows[-1]["best"] == seen[-1].last.best
        w = c.workers()
        assert w.local and w.workers[0].address == "local"


def test_load_genome_round_trips_the_layout(run):
    _, run_dir, _ = run
    path = os.path.join(run_dir, "champion.mlg")
    wait_for(lambda: os.path.exists(path), "champion.mlg")
    raw = open(path, "rb").read()
    g = mlin.load_genome(path)
    assert g.to_bytes() == raw
    assert g.params.dtype == np.float32 and g.params.shape == (34309,)
    assert 0 < g.learning_rate <= 10
    shapes = {k: (v.weight.shape, v.bias.shape) for k, v in g.layers.items()}
    assert shapes == {
        "actor.l1": ((100, 10), (100,)), "actor.l2": ((100, 100), (100,)),
        "actor.l3": ((2, 100), (2,)),
        "critic.l1": ((100, 10), (100,)), "critic.l2": ((100, 100), (100,)),
        "critic.l3": ((1, 100), (1,)),
        "instinct.l1": ((100, 10), (100,)), "instinct.l2": ((100, 100), (100,)),
        "instinct.action": ((2, 100), (2,)), "instinct.suppression": ((2, 100), (2,)),
    }
    # Sizes add up to the layout (docs/SPEC.md §2): actor 11,402, log_std 2,
    # critic 11,301, instinct 11,604.
    size = lambda net: sum(v.weight.size + v.bias.size for v in g.network(net).values())
    assert (size("actor"), g.log_std.size, size("critic"), size("instinct")) == \
        (11402, 2, 11301, 11604)
    assert g.policy.size == 22705 and g.instinct.size == 11604
    # Column-major weights: element (o, i) at offset + o + out * i.
    flat = np.frombuffer(raw[20:], dtype="<f4")
    for name, (off, n_out, n_in) in mg.LAYOUT.items():
        w = g.layers[name].weight
        for o, i in ((0, 0), (n_out - 1, 0), (0, n_in - 1), (n_out - 1, n_in - 1)):
            assert w[o, i] == flat[off + o + n_out * i], name
        assert g.layers[name].bias[-1] == flat[off + n_out * n_in + n_out - 1]
    # A changed parameter goes back to its place.
    g.layers["instinct.suppression"].weight[1, 99] = 0.5
    again = mlin.parse_genome(g.to_bytes())
    off, n_out, _ = mg.LAYOUT["instinct.suppression"]
    assert again.params[off + 1 + n_out * 99] == np.float32(0.5)
    with pytest.raises(ValueError, match="MLG1"):
        mlin.parse_genome(b"nope" + raw[4:])
    with pytest.raises(ValueError, match="bytes"):
        mlin.parse_genome(raw[:-4])


def test_safety_point_goal_genomes_have_their_own_layout():
    # docs/SPEC.md §7: a Safety Gym PointGoal1 champion (committed) has 60
    # observation inputs, layout version 2 and 49,309 parameters.
    path = os.path.join(ROOT, "results", "safety", "mlin_safety_s1", "champion.mlg")
    raw = open(path, "rb").read()
    g = mlin.load_genome(path)
    assert g.obs_dim == 60 and g.params.shape == (49309,)
    assert g.to_bytes() == raw
    assert g.layers["actor.l1"].weight.shape == (100, 60)
    assert g.layout == mlin.layout(60)


def test_point_goal_genomes_have_their_own_layout():
    # docs/SPEC.md §6: a PointGoal champion (committed) has 36 observation
    # inputs, layout version 2 and 42,109 parameters.
    path = os.path.join(ROOT, "results", "pointgoal", "mlin_pointgoal_s1", "champion.mlg")
    raw = open(path, "rb").read()
    g = mlin.load_genome(path)
    assert g.obs_dim == 36 and g.params.shape == (42109,)
    assert g.to_bytes() == raw
    assert g.layers["actor.l1"].weight.shape == (100, 36)
    assert g.layers["instinct.l1"].weight.shape == (100, 36)
    assert g.policy.size + g.instinct.size == 42109
    assert g.instinct.size == 11604 + 26 * 100
    # Its layout's offsets place the file's floats (column-major weights).
    assert g.layout == mlin.layout(36) and g.layout != mlin.LAYOUT
    flat = np.frombuffer(raw[20:], dtype="<f4")
    for name, (off, n_out, n_in) in g.layout.items():
        assert g.layers[name].weight.shape == (n_out, n_in), name
        assert g.layers[name].weight[n_out - 1, n_in - 1] == \
            flat[off + n_out * n_in - 1], name
        assert g.layers[name].bias[-1] == flat[off + n_out * n_in + n_out - 1], name
    with pytest.raises(ValueError, match="version 1"):
        mlin.parse_genome(raw[:4] + (1).to_bytes(4, "little") + raw[8:])


def test_installs_offline_into_a_venv(tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)],
                   check=True, timeout=120)
    py = str(venv / "bin" / "python")
    # From a copy: pip builds in the source dir (build/, *.egg-info).
    src = tmp_path / "src"
    shutil.copytree(os.path.join(ROOT, "python"), str(src),
                    ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    r = subprocess.run([py, "-m", "pip", "install", "--no-build-isolation", "--no-deps",
                        "--no-index", str(src)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    r = subprocess.run([py, "-c", "import mlin, mlin.client, os; "
                        "print(os.path.dirname(mlin.__file__))"],
                       capture_output=True, text=True, timeout=60, cwd=str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "site-packages" in r.stdout


@pytest.fixture(scope="module")
def service():
    """A --serve coordinator over one worker; its address and runs root."""
    tmp = tempfile.mkdtemp(prefix="mlin_py_service_")
    logs, procs = [], []

    def spawn(args, name):
        log = open(os.path.join(tmp, name + ".log"), "w")
        logs.append(log)
        procs.append(subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=log))
        return procs[-1]

    def port_of(p, pf):
        def ready():
            if p.poll() is not None:
                raise AssertionError("%s exited: %s" % (p.args[0], p.returncode))
            if os.path.exists(pf):
                t = open(pf).read().strip()
                return int(t) if t else None
        return wait_for(ready, "port file " + pf)

    wpf = os.path.join(tmp, "worker.port")
    w = spawn([os.path.join(BUILD, "worker", "mlin_worker"), "--listen=127.0.0.1:0",
               "--port_file=" + wpf, "--threads=1"], "worker")
    wport = port_of(w, wpf)
    root = os.path.join(tmp, "root")
    cpf = os.path.join(tmp, "service.port")
    c = spawn([os.path.join(BUILD, "coordinator", "mlin_coordinator"), "--serve",
               "--runs_root=" + root, "--workers=127.0.0.1:%d" % wport,
               "--listen=127.0.0.1:0", "--port_file=" + cpf, "--http_listen="], "service")
    yield "127.0.0.1:%d" % port_of(c, cpf), root
    for p in procs:
        p.kill()
        p.wait(timeout=30)
    for log in logs:
        log.close()
    shutil.rmtree(tmp, ignore_errors=True)


def test_submit_list_watch_and_cancel_runs(service):
    import grpc
    address, root = service
    pb = mlin.client.service_pb2
    with open(os.path.join(ROOT, "configs", "tiny.textproto")) as f:
        tiny = f.read()
    with open(os.path.join(ROOT, "tests", "data", "slow.textproto")) as f:
        slow = f.read().replace("generations: 8", "generations: 200")
    with mlin.Client(address) as c:
        assert c.submit(tiny, name="py_tiny", weight=2) == "py_tiny"
        assert c.submit(slow, name="py_slow") == "py_slow"
        states = [s.state for s in c.watch(max_seconds=TIMEOUT, run="py_tiny")]
        assert states[-1] == pb.RUN_STATE_FINISHED
        champ = c.champion(run="py_tiny")
        with open(os.path.join(root, "py_tiny", "champion.mlg"), "rb") as f:
            assert champ.genome == f.read()
        runs = {r.name: r for r in c.runs()}
        assert set(runs) == {"py_tiny", "py_slow"}
        assert runs["py_tiny"].weight == 2 and runs["py_tiny"].has_best
        c.cancel("py_slow")
        last = list(c.watch(max_seconds=TIMEOUT, run="py_slow"))[-1]
        assert last.state == pb.RUN_STATE_CANCELLED
        with pytest.raises(grpc.RpcError) as e:
            c.submit(tiny, name="py_tiny")
        assert e.value.code() == grpc.StatusCode.ALREADY_EXISTS
        with pytest.raises(grpc.RpcError) as e:
            c.submit("evolution { population: 1 }", name="py_bad")
        assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
        assert "config_text:" in e.value.details()
        with pytest.raises(grpc.RpcError) as e:
            c.status()  # two runs: name one
        assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
