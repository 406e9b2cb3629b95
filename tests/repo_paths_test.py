#!/usr/bin/python3
"""Every repository path that the scripts, docs and build files name exists.

Scans the tracked (and not ignored) *.md, *.sh, *.py, CMakeLists.txt,
Dockerfile, .ci/run and everything under deploy/ for tokens that look like
a path inside the repository: a top-level folder of the tree followed by a
slash ("common/math/rng.h", "results/paper/", "tests/golden"). Each must be a
file or folder of the tree, or:
  - a pattern ("results/<run>/best/", "docs/tables/adapt_s*.json",
    "paper_adapt_s%d.json", "s$s", "s{1,2,3}"), which must match one;
  - a build target named after its source ("worker/evaluation_service_test"
    for worker/evaluation_service_test.cc);
  - an output that a script or the build creates (OUTPUTS below).
${CMAKE_CURRENT_SOURCE_DIR}/x in a CMakeLists.txt is read as that folder's
x, and ${PROJECT_SOURCE_DIR}/x as the top-level x. A token inside another
path (/build/tools/mlinctl, $BUILD/tools/mlinctl, ../docs/x) is not a
repository path and is not checked.

Fails listing file:line and the token for each that names nothing.

  /usr/bin/python3 tests/repo_paths_test.py --root=.

Standard library only. Exit 0 when every path resolves, 1 otherwise.
"""
import argparse
import fnmatch
import os
import re
import subprocess
import sys

# Paths that name what a script or the build writes, not what the tree holds
# (patterns), each with what creates it.
OUTPUTS = (
    "build/*",    # the CMake build folder (scripts/build.sh)
    "build-*",    # other build folders (scripts/numerics_check.sh)
    "runs/*",     # coordinators' run dirs (analysis/reproduce_runs.sh; gitignored)
    "certs/*",    # deploy/make_certs.sh
    "python/mlin/v1/*_pb2*.py",  # the Python stubs (python/generate_stubs.sh)
    "python/build/*",            # pip's build folder
    "results/paper/*/resume/*",  # analysis/reproduce_runs.sh --paper --snapshot
)
# Extensions a source has when a token names the build target made from it.
TARGET_SOURCES = (".cc", ".py", ".sh")

PATTERN_CHARS = re.compile(r"[*?<>{}$%\[]")


def list_files(root):
    """Tracked and not-ignored files, relative to root; a plain walk if git
    is unavailable."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
            cwd=root, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            check=True).stdout
        files = [p for p in out.decode("utf-8", "replace").split("\0") if p]
    except (OSError, subprocess.CalledProcessError):
        files = []
        for dirpath, dirnames, filenames in os.walk(root):
            rel_dir = os.path.relpath(dirpath, root)
            dirnames[:] = [d for d in dirnames if not d.startswith(".git")
                           and not d.startswith("build") and d != "runs"]
            for f in filenames:
                files.append(os.path.normpath(os.path.join(rel_dir, f)))
    # A deleted file git still lists names nothing.
    return sorted({f.replace(os.sep, "/") for f in files
                   if os.path.lexists(os.path.join(root, f))})


def scanned(path):
    """Whether the file is one whose paths this test checks."""
    base = path.rsplit("/", 1)[-1]
    return (path.endswith((".md", ".sh", ".py")) or base in ("CMakeLists.txt", "Dockerfile")
            or path == ".ci/run" or path.startswith("deploy/"))


def folders(files):
    out = set()
    for f in files:
        parts = f.split("/")[:-1]
        for i in range(1, len(parts) + 1):
            out.add("/".join(parts[:i]))
    return out


def token_regex(tops):
    """A top-level folder and a slash, not inside another path or word, then
    path characters (pattern characters included)."""
    names = "|".join(re.escape(t) for t in sorted(tops, key=len, reverse=True))
    return re.compile(r"(?<![\w./$\-{}~])(?:%s)/[\w.\-/*?<>{}$%%\[\],]*" % names)


def strip(token):
    """The path without what ends the sentence or the code around it."""
    token = token.rstrip(".,:;")
    # A brace or bracket the token did not open belongs to the code.
    while token and token[-1] in "}]" and token.count(token[-1]) > token.count(
            "{" if token[-1] == "}" else "["):
        token = token[:-1].rstrip(".,:;")
    return token


def as_glob(token):
    """A pattern for fnmatch: placeholders and variables become '*'."""
    g = re.sub(r"<[^<>/]*>", "*", token)
    g = re.sub(r"\$\{[^}/]*\}|\$\([^)/]*\)|\$\w+", "*", g)
    g = re.sub(r"%0?\d*[dsfg]", "*", g)
    # "$(...)" with quotes inside ends the token at its "$".
    return re.sub(r"\$$", "*", g)


def expand_braces(g):
    """'a{1,2}b' -> ['a1b', 'a2b']; 'a{1..5}b' -> ['a*b']."""
    m = re.search(r"\{([^{}]*)\}", g)
    if not m:
        return [g]
    inner = m.group(1)
    alts = ["*"] if ".." in inner or "," not in inner else inner.split(",")
    out = []
    for a in alts:
        out.extend(expand_braces(g[:m.start()] + a + g[m.end():]))
    return out


def resolves(token, files, dirs):
    path = token.rstrip("/")
    want_dir = token.endswith("/")
    if any(fnmatch.fnmatchcase(g, o) for g in expand_braces(as_glob(token)) for o in OUTPUTS):
        return True
    if not PATTERN_CHARS.search(token):
        if path in dirs or (not want_dir and (
                path in files or any(path + e in files for e in TARGET_SOURCES))):
            return True
        return False
    pool = sorted(dirs) if want_dir else sorted(files | dirs)
    for g in expand_braces(as_glob(path)):
        if any(fnmatch.fnmatchcase(p, g) for p in pool):
            return True
        if not want_dir and any(fnmatch.fnmatchcase(p, g + e) for e in TARGET_SOURCES
                                for p in files):
            return True
    return False


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default=".", help="the repository root")
    parser.add_argument("--list", action="store_true", help="print every path found")
    args = parser.parse_args()
    root = os.path.abspath(args.root)

    files = list_files(root)
    file_set = set(files)
    dirs = folders(files)
    tops = {f.split("/", 1)[0] for f in files if "/" in f}
    tops.update(re.split(r"[/*-]", o)[0] for o in OUTPUTS)
    find = token_regex(tops)

    checked = 0
    failures = []
    for rel in files:
        if not scanned(rel):
            continue
        try:
            with open(os.path.join(root, rel), "rb") as f:
                data = f.read()
        except OSError:
            continue
        if b"\0" in data[:8192]:
            continue
        here = os.path.dirname(rel)
        for n, line in enumerate(data.decode("utf-8", "replace").splitlines(), 1):
            if rel.endswith("CMakeLists.txt"):
                line = line.replace("${CMAKE_CURRENT_SOURCE_DIR}/", " " + (
                    here + "/" if here else ""))
                line = line.replace("${PROJECT_SOURCE_DIR}/", " ").replace(
                    "${CMAKE_SOURCE_DIR}/", " ")
            for m in find.finditer(line):
                token = strip(m.group(0))
                if "/" not in token:
                    continue
                checked += 1
                ok = resolves(token, file_set, dirs)
                if args.list:
                    print("%s:%d: %s%s" % (rel, n, token, "" if ok else "  <- missing"))
                if not ok:
                    failures.append("%s:%d: %s" % (rel, n, token))

    if failures:
        print("FAIL: %d of %d repository paths name nothing in the tree:" % (
            len(failures), checked))
        for f in failures:
            print("  " + f)
        return 1
    print("OK: %d repository paths checked (top-level folders: %s)" % (
        checked, ", ".join(sorted(tops))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
