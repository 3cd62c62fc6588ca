"""The package has no import cycle.

The static check reads every module's imports (function-level ones included:
they work at run time but tie the modules together all the same) and looks
for a cycle.  A cycle at module level would also show up as an ImportError (a
name read from a half-initialized module) for some import order; the modules
that sat on the old cycles are imported alone, each in a fresh interpreter
(every module would take minutes: each interpreter imports CasADi).
"""

from __future__ import annotations

import ast
import os
import pathlib
import subprocess
import sys

SRC = pathlib.Path(__file__).resolve().parents[1] / "src"
PACKAGE = SRC / "invoc"


def _modules() -> dict[str, tuple[pathlib.Path, bool]]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        is_package = parts[-1] == "__init__"
        if is_package:
            parts = parts[:-1]
        out[".".join(parts)] = (path, is_package)
    return out


#: Modules that were on import cycles before (trajectory <-> observe, the
#: forward package <-> its solvers, the ioc package <-> its methods).
ENTRY_POINTS = ("invoc.trajectory", "invoc.observe.splines", "invoc.forward.indirect",
                "invoc.ioc.residual")


def test_former_cycle_members_import_alone_in_a_fresh_interpreter():
    names = list(ENTRY_POINTS)
    assert set(names) <= set(_modules())
    script = ("import subprocess, sys\n"
              "bad = []\n"
              "for name in sys.argv[1:]:\n"
              "    r = subprocess.run([sys.executable, '-c', f'import {name}'],\n"
              "                       capture_output=True, text=True)\n"
              "    if r.returncode:\n"
              "        bad.append((name, r.stderr.strip().splitlines()[-1]))\n"
              "print(bad)\n"
              "sys.exit(1 if bad else 0)\n")
    env = dict(os.environ, PYTHONPATH=str(SRC))
    r = subprocess.run([sys.executable, "-c", script, *names], capture_output=True,
                       text=True, env=env)
    assert r.returncode == 0, r.stdout + r.stderr


def _dependencies(modules) -> dict[str, set[str]]:
    graph = {}
    for name, (path, is_package) in modules.items():
        tree = ast.parse(path.read_text())
        typing_only = {id(n) for node in ast.walk(tree)
                       if isinstance(node, ast.If) and getattr(node.test, "id", "") == "TYPE_CHECKING"
                       for n in ast.walk(node)}
        deps = set()
        for node in ast.walk(tree):
            if id(node) in typing_only:
                continue
            if isinstance(node, ast.Import):
                deps.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = name.split(".") if is_package else name.split(".")[:-1]
                if node.level > 1:
                    base = base[:len(base) - node.level + 1]
                target = (".".join(base + [node.module] if node.module else base)
                          if node.level else node.module or "")
                for a in node.names:
                    sub = f"{target}.{a.name}"
                    deps.add(sub if sub in modules else target)
        graph[name] = {d for d in deps if d in modules and d != name}
    return graph


def test_import_graph_has_no_cycle():
    graph = _dependencies(_modules())
    state: dict[str, int] = {}   # 1 on the stack, 2 done
    cycles = []

    def visit(node, path):
        state[node] = 1
        for dep in sorted(graph[node]):
            if state.get(dep) == 1:
                cycles.append(path[path.index(dep):] + [dep])
            elif dep not in state:
                visit(dep, path + [dep])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert cycles == []
