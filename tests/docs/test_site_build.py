"""The documentation site builds in strict mode and its API reference is complete.

``mkdocs build --strict`` fails on a broken link or anchor, a nav entry
without a page, an unresolved cross-reference and a docstring mkdocstrings
cannot render (mkdocs.yml says which checks are on). The build runs once per
test session (a few seconds); the reference's completeness is read from the
site's Sphinx-style inventory ``objects.inv``, which lists every object
mkdocstrings rendered.
"""

from __future__ import annotations

import importlib
import inspect
import os
import pathlib
import subprocess
import sys
import zlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
SRC = ROOT / "src"


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> pathlib.Path:
    out = tmp_path_factory.mktemp("site")
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1", DISABLE_MKDOCS_2_WARNING="true")
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict",
                           "--config-file", str(ROOT / "mkdocs.yml"), "--site-dir", str(out)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{proc.stdout}\n{proc.stderr}"
    return out


def read_inventory(path: pathlib.Path) -> set[str]:
    """Object names of a Sphinx inventory (version 2: four header lines, zlib body)."""
    data = path.read_bytes()
    header_end = 0
    for _ in range(4):
        header_end = data.index(b"\n", header_end) + 1
    assert data.startswith(b"# Sphinx inventory version 2"), "not a version 2 inventory"
    body = zlib.decompress(data[header_end:]).decode()
    return {line.split(" ", 1)[0] for line in body.splitlines() if line.strip()}


def public_modules() -> list[str]:
    """Every module and package of invoc with no private part in its dotted name."""
    names = []
    for path in sorted((SRC / "invoc").rglob("*.py")):
        parts = path.relative_to(SRC).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if parts[-1] == "__main__" or any(p.startswith("_") for p in parts):
            continue
        names.append(".".join(parts))
    return names


def public_names(module) -> list[str]:
    """``__all__``, or else the functions and classes the module defines without an underscore."""
    if hasattr(module, "__all__"):
        return [n for n in module.__all__ if not n.startswith("__")]
    return [n for n, obj in vars(module).items()
            if not n.startswith("_") and (inspect.isfunction(obj) or inspect.isclass(obj))
            and obj.__module__ == module.__name__]


def test_strict_build_writes_every_section(site):
    for page in ["index.html", "getting-started/index.html", "tutorial/your-own-system/index.html",
                 "methods/residual/index.html", "solvers/collocation/index.html",
                 "gallery/index.html", "misprints/index.html", "reference/invoc/index.html",
                 "cli/index.html"]:
        assert (site / page).is_file(), f"{page} missing from the built site"


def test_every_public_name_is_in_the_reference(site, monkeypatch):
    monkeypatch.syspath_prepend(str(SRC))
    documented = read_inventory(site / "objects.inv")
    missing = []
    for modname in public_modules():
        assert modname in documented, f"module {modname} has no reference page"
        module = importlib.import_module(modname)
        for name in public_names(module):
            obj = getattr(module, name)
            # An object re-exported by a package counts where it is rendered:
            # under the package or at its defining module.
            where = {f"{modname}.{name}"}
            home = getattr(obj, "__module__", None)
            if home and hasattr(obj, "__qualname__"):
                where.add(f"{home}.{obj.__qualname__}")
            if not where & documented:
                missing.append(f"{modname}.{name}")
    assert not missing, f"public names missing from the API reference: {missing}"


def test_gallery_shows_every_result(site):
    """Every figure and table of docs/results/ is on the gallery page (curated or appended)."""
    html = (site / "gallery" / "index.html").read_text()
    for path in sorted((ROOT / "docs" / "results").iterdir()):
        if path.name != "README.md" and path.suffix in (".png", ".svg", ".md", ".csv"):
            assert f"results/{path.name}" in html or f"results/{path.stem}/" in html, \
                f"{path.name} is not in the gallery"


def test_cli_page_lists_every_command_and_experiment(site, monkeypatch):
    monkeypatch.syspath_prepend(str(SRC))
    from invoc.cli import SUBCOMMANDS
    from invoc.experiments import EXPERIMENTS

    html = (site / "cli" / "index.html").read_text()
    for name in SUBCOMMANDS:
        assert f"usage: invoc {name}" in html, f"invoc {name} missing from the CLI page"
    for name in EXPERIMENTS:
        assert f"<code>{name}</code>" in html, f"experiment {name} missing from the CLI page"


def test_reference_shows_no_restructuredtext(site):
    """reST math and roles in docstrings are rewritten (tools/griffe_rst.py), not shown verbatim."""
    leftovers = []
    for page in (site / "reference").rglob("index.html"):
        html = page.read_text()
        for marker in (".. math::", ":func:`", ":class:`", ":mod:`", ":math:`", ":meth:`"):
            if marker in html:
                leftovers.append(f"{page.relative_to(site)}: {marker}")
    assert not leftovers, leftovers
    assert '<div class="arithmatex">' in (site / "reference/invoc/forward/indirect/index.html").read_text()
