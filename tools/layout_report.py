"""Measure the layout: the project's import graph and its cycles, function-local imports of the
project's own modules, the longest function per package, and the files and functions one
``env.step()`` and one ``PaperController.act()`` visit.

    python tools/layout_report.py            # markdown on stdout

Reads the source with ``ast`` (imports, function lengths) and traces one call of each with
``sys.setprofile`` (Python-level calls only: compiled numba code shows as the one call into it).
"""

from __future__ import annotations

import ast
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("fftenv", "baselines")


def _modules():
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            yield ".".join(parts), path


def _resolve(module, node, is_pkg):
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    base = module.split(".") if is_pkg else module.split(".")[:-1]
    if node.level:
        base = base[: len(base) - node.level + 1]
        stem = ".".join(base + ([node.module] if node.module else []))
    else:
        stem = node.module or ""
    return [stem] + [f"{stem}.{a.name}" for a in node.names]


def import_graph():
    mods = dict(_modules())
    graph, local = defaultdict(set), []
    for mod, path in mods.items():
        tree = ast.parse(path.read_text())
        parents = {}
        for node in ast.walk(tree):
            for child in ast.iter_child_nodes(node):
                parents[child] = node
        for node in ast.walk(tree):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            targets = {t for t in _resolve(mod, node, path.name == "__init__.py") if t in mods}
            targets.discard(mod)
            if not targets:
                continue
            graph[mod] |= targets
            p = parents.get(node)
            while p is not None and not isinstance(p, (ast.FunctionDef, ast.AsyncFunctionDef)):
                p = parents.get(p)
            if p is not None:
                local.append((mod, p.name, sorted(targets)))
    return mods, graph, local


def cycles(graph):
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out, n = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = n[0]
        n[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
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
                out.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in list(graph):
        if v not in index:
            visit(v)
    return out


def longest_functions(mods):
    best = {}
    for mod, path in mods.items():
        top = ".".join(mod.split(".")[:2]) if mod.count(".") else mod
        pkg = top if (ROOT / top.replace(".", "/")).is_dir() else mod.split(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > best.get(pkg, (0,))[0]:
                    best[pkg] = (n, f"{mod}.{node.name}")
    return best


def long_functions(mods, limit=80):
    """``[(lines, function)]`` of every function over ``limit`` lines, longest first."""
    out = []
    for mod, path in mods.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > limit:
                    out.append((n, f"{mod}.{node.name}"))
    return sorted(out, reverse=True)


def trace(fn):
    seen = []

    def prof(frame, event, arg):
        if event == "call":
            f = Path(frame.f_code.co_filename)
            if f.suffix == ".py" and f.parts[len(ROOT.parts):][:1] in (("fftenv",), ("baselines",)) \
                    and ROOT in f.parents:
                seen.append((str(f.relative_to(ROOT)), frame.f_code.co_name))

    sys.setprofile(prof)
    try:
        fn()
    finally:
        sys.setprofile(None)
    files = sorted({f for f, _ in seen})
    funcs = sorted(set(seen))
    return files, funcs


def main():
    sys.path.insert(0, str(ROOT))
    mods, graph, local = import_graph()
    print("# Layout report\n")
    print(f"{len(mods)} modules, {sum(len(v) for v in graph.values())} internal import edges.\n")
    cyc = cycles(graph)
    print(f"## Import cycles: {len(cyc)}\n")
    for c in cyc:
        print("- " + " <-> ".join(c))
    print(f"\n## Function-local imports of the project's own modules: {len(local)}\n")
    for mod, fn, t in local:
        print(f"- {mod}.{fn} -> {', '.join(t)}")
    print("\n## Longest function per package\n\n| package | lines | function |\n|---|---|---|")
    for pkg, (n, name) in sorted(longest_functions(mods).items()):
        print(f"| {pkg} | {n} | `{name}` |")
    longs = long_functions(mods)
    print(f"\n## Functions over 80 lines: {len(longs)}\n")
    for n, name in longs:
        print(f"- {n} `{name}`")

    import fftenv  # noqa: E402  (after sys.path)
    from baselines import PaperController

    env = fftenv.parallel_env(scenario="paper")
    ctrl = PaperController("fftESO", env=env)
    obs, infos = env.reset(seed=0)
    act = ctrl.act(obs, infos)
    env.step(act)  # warm (compilation, caches)
    obs, _, _, _, infos = env.step(act)
    for name, call in (("env.step()", lambda: env.step(act)), ("PaperController.act()", lambda: ctrl.act(obs, infos))):
        files, funcs = trace(call)
        print(f"\n## One {name}: {len(files)} files, {len(funcs)} functions\n")
        for f in files:
            print(f"- {f}: " + ", ".join(sorted({fn for ff, fn in funcs if ff == f})))


if __name__ == "__main__":
    main()
