"""Output files get the mode a plain ``open`` gives and follow symbolic links
(issue 17, defect 9: every output was 0600, a replaced 0644 file too, and a
link at the output path was replaced by a regular file)."""

import json
import os
import stat

import numpy as np

from invoc import Trajectory
from invoc.cli._data import write_json
from invoc.observe import write_observations

T = np.linspace(0.0, 1.0, 5)
OBS = Trajectory(T, np.column_stack([T, T ** 2]), T[:, None])


def _mode(path):
    return stat.S_IMODE(os.stat(path).st_mode)


def _writers(tmp_path):
    return [(tmp_path / "a.json", lambda p: write_json(str(p), {"a": 1})),
            (tmp_path / "b.csv", lambda p: write_observations(p, OBS)),
            (tmp_path / "c.npz", lambda p: OBS.save(p))]


def test_new_files_respect_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        for path, write in _writers(tmp_path):
            write(path)
            assert _mode(path) == 0o644, path
    finally:
        os.umask(old)


def test_a_replaced_file_keeps_its_mode(tmp_path):
    for path, write in _writers(tmp_path):
        path.write_text("old")
        os.chmod(path, 0o640)
        write(path)
        assert _mode(path) == 0o640 and path.read_bytes() != b"old"


def test_a_symlink_is_followed(tmp_path):
    target = tmp_path / "real.json"
    target.write_text("{}")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    write_json(str(link), {"a": 2})
    assert link.is_symlink() and json.loads(target.read_text()) == {"a": 2}
    assert sorted(os.listdir(tmp_path)) == ["link.json", "real.json"]
