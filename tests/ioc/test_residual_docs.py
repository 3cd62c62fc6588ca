"""Run every ```python block of docs/residual.md, in order, so its examples never rot.

The blocks check themselves against the weights that generated their data
(printed); here the namespace they leave behind is checked as well.
"""

import pathlib
import re

import numpy as np

DOC = pathlib.Path(__file__).resolve().parents[2] / "docs" / "residual.md"


def test_docs_python_blocks_run(capsys):
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    assert len(blocks) >= 3
    ns: dict = {}
    for i, block in enumerate(blocks):
        exec(compile(block, f"docs/residual.md python block {i + 1}", "exec"), ns)
    truth = ns["truth"] / ns["truth"][0]
    assert np.sum((ns["result"].weights - truth) ** 2) <= 1e-8
    assert np.sum((ns["pooled"].weights - truth) ** 2) <= 1e-8
    assert ns["caught"][0].category.__name__ == "IdentifiabilityWarning"
    np.testing.assert_allclose(np.abs(ns["r"].unidentified[0]), [1, 0, 0, 0, 0], atol=1e-9)
