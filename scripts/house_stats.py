#!/usr/bin/env python3
"""The shape of the tree, as Markdown tables: the ten largest source files
and functions (C++ definitions that start at column 0, Python defs), the
files per folder, and the include graph between folders with its cycles.
tests/include_layers_test.py is what enforces the layers; this is for
reading them (and for before/after comparisons of a restructuring).

  scripts/house_stats.py [REPO_DIR]
"""
import collections, os, re, subprocess, sys

root = sys.argv[1] if len(sys.argv) > 1 else '.'
os.chdir(root)
files = subprocess.check_output(['git', 'ls-files'], text=True).split()
src = [f for f in files if re.search(r'\.(cc|h|py|sh)$', f)
       and not f.startswith('results/')]

def lines(f):
    with open(f, errors='replace') as fh:
        return fh.read().split('\n')

print('## Ten largest source files')
sizes = sorted(((len(lines(f)), f) for f in src), reverse=True)[:10]
for n, f in sizes:
    print(f'| {f} | {n} |')

print('\n## Ten largest functions (C++ definitions at column 0; Python defs)')
funcs = []
for f in src:
    L = lines(f)
    if f.endswith(('.cc', '.h')):
        start = None
        for i, l in enumerate(L):
            if start is None and re.match(r'^[A-Za-z].*[A-Za-z0-9_>]\s*\(', l) \
                    and not l.startswith(('#', 'namespace', 'struct', 'class', 'enum', 'using', 'typedef', 'static_assert', 'extern')):
                # Find the opening brace within a few lines.
                for j in range(i, min(i + 8, len(L))):
                    if L[j].rstrip().endswith(';') and '{' not in L[j]:
                        break
                    if L[j].rstrip().endswith('{'):
                        start = (i, l)
                        break
            elif start is not None and L[i] == '}':
                m = re.search(r'([A-Za-z_][A-Za-z0-9_:~]*)\s*\(', start[1])
                funcs.append((i - start[0] + 1, f'{f}:{start[0]+1}', m.group(1) if m else start[1][:40]))
                start = None
    elif f.endswith('.py'):
        defs = [(i, re.match(r'^(\s*)def (\w+)', l)) for i, l in enumerate(L)]
        defs = [(i, m) for i, m in defs if m]
        for k, (i, m) in enumerate(defs):
            ind = len(m.group(1))
            end = len(L)
            for j in range(i + 1, len(L)):
                if L[j].strip() and (len(L[j]) - len(L[j].lstrip())) <= ind:
                    end = j
                    break
            funcs.append((end - i, f'{f}:{i+1}', m.group(2)))
for n, where, name in sorted(funcs, reverse=True)[:10]:
    print(f'| {name} | {where} | {n} |')

print('\n## Files per folder (tracked, source and docs)')
per = collections.Counter(os.path.dirname(f) or '.' for f in files
                          if not f.startswith('results/'))
for d, n in sorted(per.items()):
    print(f'| {d} | {n} |')

print('\n## Include graph between folders (C++)')
edges = collections.Counter()
for f in src:
    if not f.endswith(('.cc', '.h')):
        continue
    a = os.path.dirname(f)
    for l in lines(f):
        m = re.match(r'#include "([^"]+)/[^/"]+"', l)
        if m and m.group(1).startswith('mlin/v1'):
            b = 'proto'
            if b != a:
                edges[(a, b)] += 1
        elif m and os.path.isdir(m.group(1)):
            b = m.group(1)
            if b != a:
                edges[(a, b)] += 1
for (a, b), n in sorted(edges.items()):
    print(f'| {a} | {b} | {n} |')
g = collections.defaultdict(set)
for a, b in edges:
    g[a].add(b)
# Cycles: strongly connected components of size > 1.
index, low, stack, on, comps, c = {}, {}, [], set(), [], [0]
def sc(v):
    index[v] = low[v] = c[0]; c[0] += 1; stack.append(v); on.add(v)
    for w in g[v]:
        if w not in index:
            sc(w); low[v] = min(low[v], low[w])
        elif w in on:
            low[v] = min(low[v], index[w])
    if low[v] == index[v]:
        comp = []
        while True:
            w = stack.pop(); on.discard(w); comp.append(w)
            if w == v: break
        if len(comp) > 1: comps.append(comp)
sys.setrecursionlimit(10000)
for v in list(g):
    if v not in index: sc(v)
print('\ncycles:', comps or 'none')
