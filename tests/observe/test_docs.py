"""Run every ```python block of docs/observations.md, in order, so they never rot."""

import pathlib
import re

DOC = pathlib.Path(__file__).resolve().parents[2] / "docs" / "observations.md"


def test_observations_doc_python_blocks_run(tmp_path, monkeypatch):
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    assert len(blocks) >= 4
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for i, block in enumerate(blocks):
        exec(compile(block, f"observations.md python block {i + 1}", "exec"), namespace)
    assert len(namespace["observations"]) == 2
    # the recovered turn rate against the true one, away from the ends (where
    # the smoothing splines' natural end conditions bias the derivatives)
    truth, rec = namespace["truth"], namespace["states_only"]
    inner = namespace["np"].linspace(1.0, 9.0, 400)
    err = rec.input_at(inner) - truth.input_at(inner)
    assert float((err ** 2).mean()) ** 0.5 < 0.02
