"""Experiment logs live in docs/measured-choices.md, not in parameter docstrings.

Reference: the table of docs/measured-choices.md itself.  Every parameter
description that points there names an option the table has a row for, and
no parameter description of the public fit and solve functions reports an
experiment (trials, draws, speed-ups) itself.
"""

from __future__ import annotations

import inspect
import pathlib
import re

import pytest

import invoc
from invoc.ioc import METHODS

DOC = pathlib.Path(__file__).resolve().parents[2] / "docs" / "measured-choices.md"
ROWS = [line.split("|") for line in DOC.read_text().splitlines()
        if line.startswith("| `")]
OPTIONS = {opt.strip("` ") for row in ROWS for opt in re.findall(r"`[^`]+`", row[2])}
LOG = re.compile(r"\btrials?\b|\bdraws\b|random \d+x\d+|\d+ ?% (faster|slower|more)|"
                 r"times (faster|slower)|\bwe measured\b", re.I)
FUNCTIONS = [invoc.solve_forward, invoc.fit] + sorted(set(METHODS.values()), key=str)


def _parameters(func) -> dict[str, str]:
    """Parameter name -> its description, from the numpydoc Parameters section."""
    doc = inspect.getdoc(func) or ""
    section = doc.split("Parameters\n----------\n", 1)[-1]
    section = re.split(r"\n(?:Returns|Raises|Notes|Examples|Warns|References)\n-+\n", section)[0]
    out, name = {}, None
    for line in section.splitlines():
        if line and not line.startswith(" "):
            name = line.split(":")[0].strip()
            out[name] = ""
        elif name is not None:
            out[name] += " " + line.strip()
    return out


@pytest.mark.parametrize("func", FUNCTIONS, ids=lambda f: f.__name__)
def test_parameter_docs_point_to_the_table_instead_of_logging(func):
    for name, text in _parameters(func).items():
        assert not LOG.search(text), f"{func.__name__}({name}): {LOG.search(text)[0]!r}"
        if "measured-choices.md" in text:
            names = {n.strip() for n in name.split(",")}
            if name == "**options":       # the options named in the description
                names = set(re.findall(r"``(\w+)=?``", text))
            assert names & OPTIONS, f"{func.__name__}({name}) points to a missing row"
