#!/usr/bin/python3
"""The include graph keeps its layers: no cycle between folders, the core
(common/) includes no protobuf or gRPC, each of common/'s folders includes
only the folders below it (common/CMakeLists.txt lists the order), and
common/testing/ (test support) is included by tests alone. Tests count: a
test that reaches upward is a cycle too.

  tests/include_layers_test.py [--root=.]
"""
import argparse
import collections
import os
import re
import subprocess
import sys

# common/'s folders, lowest first (common/CMakeLists.txt says what each is).
CORE_ORDER = ["math", "env", "nn", "learning", "checks", "evolution", "cli"]
INCLUDE = re.compile(r'#include "([^"]+)"')


def folder_of_include(path, root):
    if path.startswith("mlin/v1/"):
        return "proto"
    d = os.path.dirname(path)
    return d if d and os.path.isdir(os.path.join(root, d)) else None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--root", default=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    root = ap.parse_args().root
    files = subprocess.check_output(["git", "ls-files", "--cached", "--others",
                                     "--exclude-standard", "*.cc", "*.h"],
                                    cwd=root, text=True).split()
    edges = collections.defaultdict(set)
    errors = []
    for f in files:
        if not os.path.exists(os.path.join(root, f)):
            continue
        a = os.path.dirname(f)
        with open(os.path.join(root, f), errors="replace") as fh:
            for n, line in enumerate(fh, 1):
                m = INCLUDE.match(line)
                if not m:
                    continue
                inc = m.group(1)
                if a.split("/")[0] == "common" and (
                        inc.startswith(("mlin/v1/", "grpc", "google/protobuf"))):
                    errors.append("%s:%d: the core includes %s (protobuf and gRPC stay "
                                  "in wire/ and above)" % (f, n, inc))
                if f.startswith("common/testing/") and inc.startswith("common/"):
                    errors.append("%s:%d: test support includes %s (it includes nothing of "
                                  "common's, so a test of any folder may use it)" % (f, n, inc))
                if inc.startswith("common/testing/") and not f.endswith("_test.cc"):
                    errors.append("%s:%d: %s is test support, for tests only" % (f, n, inc))
                b = folder_of_include(inc, root)
                if b is None or b == a:
                    continue
                edges[a].add((b, "%s:%d" % (f, n)))
                pa, pb = a.split("/"), b.split("/")
                if pa[0] == pb[0] == "common" and len(pa) > 1 and len(pb) > 1:
                    if pa[1] in CORE_ORDER and pb[1] in CORE_ORDER and \
                            CORE_ORDER.index(pb[1]) > CORE_ORDER.index(pa[1]):
                        errors.append("%s:%d: common/%s includes common/%s, which is above it "
                                      "(order: %s)" % (f, n, pa[1], pb[1], ", ".join(CORE_ORDER)))
    # A cycle between folders: a path back to a folder from itself.
    graph = {a: {b for b, _ in bs} for a, bs in edges.items()}
    state = {}

    def visit(v, stack):
        state[v] = 1
        stack.append(v)
        for w in sorted(graph.get(v, ())):
            if state.get(w) == 1:
                cyc = stack[stack.index(w):] + [w]
                where = [next(s for b, s in edges[x] if b == y) for x, y in zip(cyc, cyc[1:])]
                errors.append("include cycle: %s (%s)" % (" -> ".join(cyc), ", ".join(where)))
            elif w not in state:
                visit(w, stack)
        stack.pop()
        state[v] = 2

    for v in sorted(graph):
        if v not in state:
            visit(v, [])
    if errors:
        print("FAIL: %d layering errors:" % len(errors))
        for e in errors:
            print("  " + e)
        sys.exit(1)
    print("ok: %d folders, %d folder edges, no cycle; the core includes no protobuf" %
          (len(graph), sum(len(g) for g in graph.values())))


if __name__ == "__main__":
    main()
