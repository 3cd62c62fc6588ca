"""No module of invoc reads another module's private attribute.

Reference: the source itself, parsed.  A read ``obj._name`` (``obj`` not
``self``/``cls``) is allowed only where the same module defines ``_name``
(its own private helper class, a ``self._name`` it assigns); an import of a
``_name`` from another module is never allowed.  Private *modules* are fine:
their public names are their interface.
"""

from __future__ import annotations

import ast
import pathlib

SRC = pathlib.Path(__file__).resolve().parents[1] / "src" / "invoc"


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def _defined(tree: ast.Module) -> set[str]:
    """Private names a module defines: functions, classes, attributes it assigns."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out.add(node.name)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            out.add(node.attr)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            out.add(node.id)
        elif isinstance(node, ast.keyword) and node.arg:
            out.add(node.arg)          # e.g. argparse set_defaults(_run=...)
    return {n for n in out if _private(n)}


def test_no_cross_module_private_reads():
    bad = []
    for path in sorted(SRC.rglob("*.py")):
        tree = ast.parse(path.read_text())
        own = _defined(tree)
        rel = path.relative_to(SRC.parent)
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.level or (node.module or "")
                                                     .startswith("invoc")):
                bad += [f"{rel}:{node.lineno}: imports {a.name} from {node.module}"
                        for a in node.names if _private(a.name)]
            if isinstance(node, ast.Attribute) and _private(node.attr) \
                    and isinstance(node.ctx, ast.Load) and node.attr not in own:
                base = node.value
                if isinstance(base, ast.Name) and base.id in ("self", "cls"):
                    continue
                if isinstance(base, ast.Name) and base.id in ("np", "numpy", "ca", "sys", "os"):
                    continue       # third-party internals are another matter
                bad.append(f"{rel}:{node.lineno}: reads {ast.unparse(node)}")
    assert not bad, "\n".join(bad)
