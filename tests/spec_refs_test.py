#!/usr/bin/python3
"""Every citation of the project's specification resolves.

Source and documentation files cite docs/SPEC.md as the word SPEC followed by
a section sign and a number (optionally N.M), sometimes a list or range
("..., <sign>4", "<sign>4-5") and sometimes a named subsection in double
quotes right after the number. This test finds every such citation in the
tracked files (`git ls-files`; binary files and the run data under results/,
all but its README.md, are skipped) and fails, listing file:line and the
citation, when docs/SPEC.md has no heading with that section number, or when
a quoted subsection name does not appear as a heading (or in bold) inside
that section. It also fails when docs/SPEC.md is missing.

  /usr/bin/python3 tests/spec_refs_test.py --root=.

Standard library only. Exit 0 when every citation resolves, 1 otherwise.
"""
import argparse
import os
import re
import subprocess
import sys

SIGN = "\u00a7"  # the section sign, spelled out so this file cites nothing
NUM = r"\d+(?:\.\d+)?"
# "SPEC", whitespace (a line break included), the sign, a number.
CITE = re.compile(r"\bSPEC\s+" + SIGN + r"\s?(" + NUM + r")")
# What may follow a cited number, matched repeatedly at the end of a match:
# a possessive, a quoted subsection name, a list item ", <sign>N" (also
# "and"/"&"), or a range "-N" (hyphen, en or em dash, sign optional).
TAIL = re.compile(
    r"(?P<poss>'s)"
    r"|[ \t]*\"(?P<name>[A-Za-z][^\"\n]{0,59})\""
    r"|\s*(?:,|and|&)\s*" + SIGN + r"\s?(?P<item>" + NUM + r")"
    r"|\s*[-\u2013\u2014]\s*" + SIGN + r"?\s?(?P<range>" + NUM +
    r")(?![\d.]*\w)")
# A heading that starts with a section number: "## 4. Evolution",
# "## " + sign + "4 Evolution", "### 4.1 Seeds".
HEADING = re.compile(
    r"^(#{1,6})\s+(?:" + SIGN + r"\s?)?(\d+(?:\.\d+)*)\.?(?=[\s:)]|$)")
ANY_HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
BOLD = re.compile(r"\*\*([^*]+)\*\*")

# Run data is a record (configs as the runs received them), not text kept in
# step with docs/SPEC.md; the index beside it is.
SKIP_PREFIXES = ("results/",)
NOT_SKIPPED = ("results/README.md",)
SPEC_PATH = os.path.join("docs", "SPEC.md")


def list_files(root):
    """Tracked files, relative to root; a plain walk if git is unavailable."""
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=root,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             check=True).stdout
        return [p for p in out.decode("utf-8", "replace").split("\0") if p]
    except (OSError, subprocess.CalledProcessError):
        files = []
        for dirpath, dirnames, filenames in os.walk(root):
            rel_dir = os.path.relpath(dirpath, root)
            dirnames[:] = [
                d for d in dirnames
                if not d.startswith(".") and not d.startswith("build")
                and os.path.normpath(os.path.join(rel_dir, d)) !=
                os.path.normpath("results")]
            for f in filenames:
                files.append(os.path.normpath(os.path.join(rel_dir, f)))
        return files


def read_text(path):
    """The file's text, or None for binary or unreadable files."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError:
        return None
    if b"\0" in data[:8192]:
        return None
    return data.decode("utf-8", "replace")


def spec_sections(text):
    """Map section number -> (names of headings and bold terms inside it).

    A section runs from its heading to the next heading of the same or a
    higher level. Names are lower-cased for the subsection check."""
    lines = text.splitlines()
    # Lines inside fenced code blocks are neither headings nor text.
    fenced = False
    for i, line in enumerate(lines):
        if line.lstrip().startswith(("```", "~~~")):
            fenced = not fenced
            lines[i] = ""
        elif fenced:
            lines[i] = ""
    starts = []  # (line index, level, number)
    for i, line in enumerate(lines):
        m = HEADING.match(line)
        if m:
            starts.append((i, len(m.group(1)), m.group(2)))
    levels = [(i, len(m.group(1)))
              for i, m in ((i, ANY_HEADING.match(l)) for i, l in enumerate(lines))
              if m]
    sections = {}
    for i, level, number in starts:
        end = len(lines)
        for j, other in levels:
            if j > i and other <= level:
                end = j
                break
        names = set()
        for line in lines[i:end]:
            h = ANY_HEADING.match(line)
            if h:
                names.add(h.group(2).lower())
            for b in BOLD.findall(line):
                names.add(b.lower())
        sections.setdefault(number, set()).update(names)
    return sections


def parse_citation(text, m):
    """[(section number, quoted name or None)] of the citation at match m,
    and the text it spans."""
    refs = [[m.group(1), None]]
    pos = m.end()
    while True:
        t = TAIL.match(text, pos)
        if not t or t.end() == pos:
            break
        if t.group("name") is not None:
            if refs[-1][1] is not None:
                break
            refs[-1][1] = t.group("name")
        elif t.group("item") is not None:
            refs.append([t.group("item"), None])
        elif t.group("range") is not None:
            lo, hi = refs[-1][0], t.group("range")
            if "." not in lo and "." not in hi and int(lo) < int(hi) <= int(lo) + 20:
                refs.extend([str(k), None] for k in range(int(lo) + 1, int(hi) + 1))
            else:
                refs.append([hi, None])
        pos = t.end()
    return refs, text[m.start():pos]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default=".", help="the repository root")
    parser.add_argument("--list", action="store_true",
                        help="print every citation found")
    args = parser.parse_args()
    root = os.path.abspath(args.root)

    spec_file = os.path.join(root, SPEC_PATH)
    spec_text = read_text(spec_file)
    if spec_text is None:
        print("FAIL: %s is missing (or unreadable)" % SPEC_PATH)
        return 1
    sections = spec_sections(spec_text)

    checked = 0
    failures = []
    for rel in sorted(list_files(root)):
        posix = rel.replace(os.sep, "/")
        if posix.startswith(SKIP_PREFIXES) and posix not in NOT_SKIPPED:
            continue
        text = read_text(os.path.join(root, rel))
        if text is None or "SPEC" not in text:
            continue
        for m in CITE.finditer(text):
            line = text.count("\n", 0, m.start()) + 1
            refs, span = parse_citation(text, m)
            cited = " ".join(span.split())
            if args.list:
                print("%s:%d: %s -> %s" % (posix, line, cited, ", ".join(
                    n + (' "%s"' % q if q else "") for n, q in refs)))
            for number, name in refs:
                checked += 1
                if number not in sections:
                    failures.append("%s:%d: %s: docs/SPEC.md has no heading "
                                    "for section %s" % (posix, line, cited,
                                                        number))
                elif name and not any(name.strip().lower() in n
                                      for n in sections[number]):
                    failures.append("%s:%d: %s: section %s of docs/SPEC.md has "
                                    "no heading or bold term \"%s\"" %
                                    (posix, line, cited, number, name))

    if failures:
        print("FAIL: %d of %d SPEC references do not resolve:" %
              (len(failures), checked))
        for f in failures:
            print("  " + f)
        return 1
    print("OK: %d SPEC references checked against %s (sections: %s)" %
          (checked, SPEC_PATH, ", ".join(sorted(sections, key=lambda s: [
              int(p) for p in s.split(".")]))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
