#!/usr/bin/env python3
"""The mlin.v1 protobuf and gRPC stubs, generated from proto/mlin/v1/ (protoc
3.21 and grpc_python_plugin, from Debian's protobuf-compiler and
protobuf-compiler-grpc; Debian's python3-grpc-tools is too old for proto3
`optional`). The one generator: python/generate_stubs.sh and the CMake
build run it as a script, the tests through load().

    python/mlin/stubs.py [--out=DIR]   # DIR/mlin/v1/*_pb2*.py (default: python/)

Only the standard library here: it runs before the stubs exist.
"""
import argparse
import fcntl
import glob
import os
import shutil
import subprocess
import sys
import tempfile
import types

PYTHON_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PROTO_ROOT = os.path.join(os.path.dirname(PYTHON_DIR), "proto")
V1_DIR = os.path.join(PYTHON_DIR, "mlin", "v1")
MODULES = ("checkpoint_pb2", "config_pb2", "service_pb2", "service_pb2_grpc")


def protos(proto_root=PROTO_ROOT):
    return sorted(glob.glob(os.path.join(proto_root, "mlin", "v1", "*.proto")))


def generate(out_dir=PYTHON_DIR, proto_root=PROTO_ROOT):
    """Writes the stubs of proto_root/mlin/v1/*.proto under
    out_dir/mlin/v1/; returns the modules written. Each file is written
    beside and renamed into place, so a reader never sees half a module."""
    plugin = shutil.which("grpc_python_plugin")
    if not plugin:
        raise RuntimeError("grpc_python_plugin not found (apt-get install "
                           "protobuf-compiler-grpc)")
    files = protos(proto_root)
    if not files:
        raise RuntimeError("no .proto files under " + os.path.join(proto_root, "mlin", "v1"))
    dest = os.path.join(out_dir, "mlin", "v1")
    os.makedirs(dest, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="mlin_stubs_", dir=dest) as tmp:
        r = subprocess.run(["protoc", "--python_out=" + tmp, "--grpc_out=" + tmp,
                            "--plugin=protoc-gen-grpc=" + plugin, "-I", proto_root] + files,
                           capture_output=True, text=True, timeout=120)
        if r.returncode != 0:
            raise RuntimeError("protoc failed: " + r.stderr.strip())
        written = sorted(os.path.basename(p) for p in
                         glob.glob(os.path.join(tmp, "mlin", "v1", "*_pb2*.py")))
        for name in written:
            os.replace(os.path.join(tmp, "mlin", "v1", name), os.path.join(dest, name))
    return written


def fresh(v1_dir=V1_DIR, proto_root=PROTO_ROOT):
    """True when every stub module is in v1_dir and newer than every proto
    (or there are no protos: an installed package)."""
    sources = protos(proto_root)
    paths = [os.path.join(v1_dir, m + ".py") for m in MODULES]
    if not all(os.path.exists(p) for p in paths):
        return False
    if not sources:
        return True
    return min(os.path.getmtime(p) for p in paths) >= \
        max(os.path.getmtime(p) for p in sources)


_loaded = None


def load():
    """The stub modules (checkpoint_pb2, config_pb2, service_pb2,
    service_pb2_grpc as attributes), importable as mlin.v1.*. Stubs that
    are missing or older than proto/ (a build that has not run the
    python_stubs target) are generated into a temporary folder that this
    process's mlin.v1 searches first; the source tree is never written."""
    global _loaded
    if _loaded is not None:
        return _loaded
    if PYTHON_DIR not in sys.path:
        sys.path.insert(0, PYTHON_DIR)
    import mlin.v1
    if not fresh():
        tmp = tempfile.mkdtemp(prefix="mlin_stubs_")
        import atexit
        atexit.register(shutil.rmtree, tmp, True)
        generate(tmp)
        mlin.v1.__path__.insert(0, os.path.join(tmp, "mlin", "v1"))
    import importlib
    _loaded = types.SimpleNamespace(
        **{m: importlib.import_module("mlin.v1." + m) for m in MODULES})
    return _loaded


def main():
    ap = argparse.ArgumentParser(description="Generates the mlin.v1 Python stubs.")
    ap.add_argument("--out", default=PYTHON_DIR,
                    help="writes OUT/mlin/v1/*_pb2*.py (default: %(default)s)")
    ap.add_argument("--proto_root", default=PROTO_ROOT)
    args = ap.parse_args()
    # One generator at a time per destination (a build and a test at once).
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(tempfile.gettempdir(), "mlin_stubs.lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            written = generate(args.out, args.proto_root)
        except RuntimeError as e:
            print("generate_stubs: %s" % e, file=sys.stderr)
            return 1
    print("generate_stubs: wrote %d modules to %s" % (
        len(written), os.path.join(args.out, "mlin", "v1")))
    return 0


if __name__ == "__main__":
    sys.exit(main())
