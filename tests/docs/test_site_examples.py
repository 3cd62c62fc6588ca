"""Every code block of every page in the site's nav runs, so none can rot.

``python`` blocks are executed in order, in one namespace per page, in a
temporary folder (as ``tests/test_readme.py`` does for the README).
``console`` blocks hold commands (``$ ...``) and the output they print:

* ``invoc`` commands are run in-process through :func:`invoc.cli.main` and
  must exit with status 0; the output shown on the page is compared with what
  they print, numbers to a relative 1e-6, lines with timings skipped;
* ``invoc experiment NAME ...`` (full reproductions: minutes to hours; their
  ``--quick`` runs are tested in ``tests/experiments``) is parsed by the real
  argument parser and its experiment, systems and methods looked up in the
  registry;
* ``pip install`` must name extras that ``pyproject.toml`` defines;
  ``python3 benchmarks/NAME.py`` (timing runs) must name an existing script;
  ``mkdocs build --strict`` / ``mkdocs serve`` are what
  ``tests/docs/test_site_build.py`` runs; ``python3 -m pytest`` is this suite.

Anything else in a console block fails the test, so a new kind of command
gets a check before it gets a page.
"""

from __future__ import annotations

import pathlib
import re
import shlex
import tomllib

import pytest
import yaml

ROOT = pathlib.Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"

# Pages whose python blocks another test already runs, with that test.
RUN_ELSEWHERE = {
    "residual.md": "tests/ioc/test_residual_docs.py",
    "observations.md": "tests/observe/test_docs.py",
    "eiv.md": "tests/ioc/test_eiv.py",
}

# Pages whose python blocks cannot run here, with the reason; they are compiled.
CANNOT_RUN = {
    "scale.md": "its examples connect to a Dask scheduler at an address of the reader's "
                "cluster (tcp://10.0.0.5:8786); tests/ioc/test_residual_dask.py and "
                "tests/experiments run the same calls on a LocalCluster",
}

# Names a page's examples take from the surrounding text rather than define.
PREAMBLES = {
    # "fit(problem, observations, ...)" on an explicit problem: the walk-through.
    "prior_methods.md": (
        "from invoc.systems import perfect_observation, walkthrough_trials\n"
        "_trial = walkthrough_trials()[0]\n"
        "problem, true_weights = _trial.problem, _trial.weights\n"
        "observations = perfect_observation(_trial)\n"),
}

FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```", re.S | re.M)


def nav_pages() -> list[str]:
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text())

    def walk(entry):
        if isinstance(entry, str):
            if entry.endswith(".md"):
                yield entry
        elif isinstance(entry, list):
            for item in entry:
                yield from walk(item)
        elif isinstance(entry, dict):
            for value in entry.values():
                yield from walk(value)
    # Pages generated at build time (the command-line reference) hold no code.
    return [p for p in walk(config["nav"]) if (DOCS / p).is_file()]


def blocks(page: str) -> list[tuple[str, str]]:
    return FENCE.findall((DOCS / page).read_text())


PAGES = nav_pages()


def test_nav_lists_the_site_sections():
    for page in ["getting-started.md", "tutorial/your-own-system.md", "methods/residual.md",
                 "methods/eiv.md", "methods/mombaur.md", "methods/abbeel-ng.md",
                 "methods/ratliff.md", "solvers/collocation.md", "solvers/indirect.md",
                 "solvers/riccati.md", "solvers/ddp.md", "methods/discrete.md",
                 "applications/index.md", "gallery.md", "misprints.md"]:
        assert page in PAGES


def test_pages_run_elsewhere_are_run_there():
    for page, test in RUN_ELSEWHERE.items():
        assert page in PAGES, f"{page} is no longer in the nav"
        assert page in (ROOT / test).read_text(), f"{test} does not run {page}"


def python_blocks(page: str) -> list[str]:
    return [body for lang, body in blocks(page) if lang in ("python", "py")]


@pytest.mark.parametrize("page", [p for p in PAGES if p in CANNOT_RUN])
def test_python_blocks_that_cannot_run_compile(page):
    code = python_blocks(page)
    assert code, f"{page} has no python blocks: remove it from CANNOT_RUN"
    for i, body in enumerate(code):
        compile(body, f"docs/{page} python block {i + 1}", "exec")


@pytest.mark.parametrize("page", [p for p in PAGES if p not in RUN_ELSEWHERE
                                  and p not in CANNOT_RUN and python_blocks(p)])
def test_python_blocks_run(page, tmp_path, monkeypatch):
    code = python_blocks(page)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    namespace: dict = {"__name__": "__docs__"}
    if page in PREAMBLES:
        exec(compile(PREAMBLES[page], f"{page} preamble", "exec"), namespace)
    for i, body in enumerate(code):
        exec(compile(body, f"docs/{page} python block {i + 1}", "exec"), namespace)


# --- console blocks ---------------------------------------------------------

NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")
TIMING = re.compile(r"\d\s*(?:ms|s)\b")


def same_line(shown: str, printed: str) -> bool:
    if NUMBER.sub("#", shown).split() != NUMBER.sub("#", printed).split():
        return False
    for a, b in zip(NUMBER.findall(shown), NUMBER.findall(printed)):
        a, b = float(a), float(b)
        if abs(a - b) > 1e-6 * max(abs(a), abs(b)) + 1e-9:
            return False
    return True


def check_output(command: str, shown: list[str], printed: str):
    lines = printed.rstrip("\n").splitlines()
    if not shown:
        return
    assert len(lines) == len(shown), (
        f"`{command}` printed {len(lines)} lines, the page shows {len(shown)}:\n{printed}")
    for s, p in zip(shown, lines):
        if TIMING.search(s):
            continue
        assert same_line(s, p), f"`{command}` printed\n  {p}\nthe page shows\n  {s}"


def check_pip(argv: list[str]):
    extras = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
                 ["optional-dependencies"])
    assert argv[:2] == ["pip", "install"], argv
    for target in argv[2:]:
        m = re.fullmatch(r"\.(?:\[([\w,-]+)\])?", target)
        assert m, f"pip install of {target!r}: only the project itself ('.', '.[extra]')"
        for extra in (m.group(1) or "").split(","):
            assert not extra or extra in extras, f"pyproject.toml has no extra {extra!r}"


def check_experiment(argv: list[str]):
    from invoc.cli import build_parser
    from invoc.experiments import EXPERIMENTS, SYSTEMS

    args = build_parser().parse_args(argv)
    assert args.name in EXPERIMENTS, f"no experiment {args.name!r}"
    for s in args.systems or ():
        assert s in SYSTEMS, f"no system {s!r}"
    for m in args.methods or ():
        assert m in EXPERIMENTS[args.name].methods, f"no method {m!r} in {args.name}"


def run_command(command: str, shown: list[str], capsys):
    from invoc.cli import main

    for part in [p.strip() for p in command.split("&&")]:
        argv = shlex.split(part, comments=True)   # a trailing "# note" is a shell comment
        if argv[:2] == ["python3", "-m"]:
            argv = argv[2:]
        elif argv[0] == "python3":
            argv = argv[1:]
        last = part == command.split("&&")[-1].strip()
        if argv[0] == "pip":
            check_pip(argv)
        elif argv == ["pytest"]:
            pass
        elif argv[0].startswith("benchmarks/"):
            # Timing runs (minutes, their figures are notes): the script must exist.
            assert (ROOT / argv[0]).is_file(), f"no benchmark {argv[0]}"
        elif argv[0] == "mkdocs":
            assert argv[1:] in (["serve"], ["build", "--strict"]), argv
        elif argv[0] == "invoc":
            if argv[1] == "experiment" and "--list" not in argv:
                check_experiment(argv[1:])
                continue
            capsys.readouterr()
            rc = main(argv[1:])
            printed = capsys.readouterr().out
            assert rc == 0, f"`{part}` exited with {rc}:\n{printed}"
            if last:
                check_output(part, shown, printed)
        else:
            raise AssertionError(f"no check for the command `{part}`")


CONSOLE_PAGES = [p for p in PAGES if any(lang == "console" for lang, _ in blocks(p))]


@pytest.mark.parametrize("page", CONSOLE_PAGES)
def test_console_blocks_run(page, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    for lang, body in blocks(page):
        if lang != "console":
            continue
        command, shown = None, []
        for line in body.splitlines() + ["$ "]:
            if line.startswith("$ "):
                if command:
                    run_command(command, shown, capsys)
                command, shown = line[2:].strip(), []
            else:
                shown.append(line)
