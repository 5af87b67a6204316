#!/usr/bin/env python3
"""Lists circles in the import graph between a crate's files (its `use crate::…` / `super::` lines).

Usage: scripts/import-cycles.py CRATE_SRC_DIR...   (e.g. core/src trainer/src)
Each `use` path (and each inline `crate::…` path) is resolved to the longest module path that is a
file of the crate; a `mod x;` declaration is not an edge, a `use x::…` of a submodule is. Prints every strongly connected component with more than one
file and exits 1 if there is one.
"""
import os
import re
import sys


def modules(src):
    """Module path (tuple) -> file, for every .rs file under src."""
    out = {}
    for root, _, files in os.walk(src):
        for f in files:
            if not f.endswith(".rs"):
                continue
            rel = os.path.relpath(os.path.join(root, f), src)[:-3].split(os.sep)
            if rel[-1] in ("mod", "lib", "main"):
                rel = rel[:-1]
            out[tuple(rel)] = os.path.join(root, f)
    return out


def use_paths(text):
    """Every path named in a `use` declaration, with braces expanded."""
    text = re.sub(r"//[^\n]*", "", text)
    for m in re.finditer(r"\buse\s+([^;]+);", text):
        yield from expand(m.group(1).replace("\n", " ").replace(" ", ""))
    # Paths used inline (crate::a::b::f(...)) count too.
    for m in re.finditer(r"\bcrate::((?:\w+::)*\w+)", text):
        yield "crate::" + m.group(1)


def expand(p):
    i = p.find("{")
    if i < 0:
        yield p
        return
    depth, j = 0, i
    for j in range(i, len(p)):
        depth += p[j] == "{"
        depth -= p[j] == "}"
        if depth == 0:
            break
    head, inner, tail = p[:i], p[i + 1 : j], p[j + 1 :]
    parts, depth, cur = [], 0, ""
    for c in inner:
        if c == "," and depth == 0:
            parts.append(cur)
            cur = ""
            continue
        depth += c == "{"
        depth -= c == "}"
        cur += c
    parts.append(cur)
    for part in parts:
        if part:
            yield from expand(head + part + tail)


def resolve(path, here, mods):
    segs = path.split("::")
    if segs[0] == "crate":
        base = []
    elif segs[0] == "super":
        base = list(here)
        while segs and segs[0] == "super":
            base = base[:-1]
            segs = segs[1:]
        segs = ["crate"] + segs
    elif segs[0] == "self":
        base = list(here)
    else:
        return None
    segs = base + [s for s in segs[1:] if s not in ("self", "*")]
    for n in range(len(segs), 0, -1):
        if tuple(segs[:n]) in mods:
            return tuple(segs[:n])
    return None


def cycles(src):
    mods = modules(src)
    edges = {m: set() for m in mods}
    for m, f in mods.items():
        text = open(f, encoding="utf-8").read()
        is_mod_file = os.path.basename(f) in ("mod.rs", "lib.rs", "main.rs")
        here = m if is_mod_file else m[:-1]
        for p in use_paths(text):
            if p.startswith("self::") and not is_mod_file:
                p = p  # self:: of a leaf file is the file itself
            t = resolve(p, here if not p.startswith("self::") else m, mods)
            # The crate root (lib.rs) is not a dependency: it only declares modules.
            if t is None or t == m or t == ():
                continue
            edges[m].add(t)
    # Tarjan's strongly connected components.
    index, low, stack, on, out, n = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = n[0]
        n[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(mods[c] for c in comp))

    sys.setrecursionlimit(10000)
    for v in edges:
        if v not in index:
            visit(v)
    return out


if __name__ == "__main__":
    found = False
    for src in sys.argv[1:]:
        for comp in cycles(src):
            found = True
            print("circle:", " <-> ".join(comp))
    sys.exit(1 if found else 0)
