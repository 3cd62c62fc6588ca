"""Write small pedestrian track files in the ETH/UCY format, from the walking model.

The tests use these instead of real data (which stays in ../shared, under its own
licence).  Usage::

    python examples/generate_pedestrian_tracks.py OUT_DIR [--tracks 12] [--seed 0]

writes ``OUT_DIR/synthetic_a.txt`` and ``OUT_DIR/synthetic_b.txt`` (two scenes with
different walkers), and ``OUT_DIR/malformed.txt`` (a copy of the first with a
broken line 3, for the reader's error messages).
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from invoc.observe.pedestrians import write_pedestrian_tracks
from invoc.systems.pedestrians import synthetic_tracks


def generate(out_dir: str, tracks: int = 12, seed: int = 0) -> list[str]:
    os.makedirs(out_dir, exist_ok=True)
    rng = np.random.default_rng(seed)
    paths = []
    for name in ("synthetic_a", "synthetic_b"):
        path = os.path.join(out_dir, f"{name}.txt")
        write_pedestrian_tracks(path, synthetic_tracks(tracks, rng))
        paths.append(path)
    with open(paths[0], encoding="utf-8") as fh:
        lines = fh.read().splitlines()
    lines[2] = lines[2].split("\t")[0] + "\t7.0\tnot-a-number\t1.0"
    bad = os.path.join(out_dir, "malformed.txt")
    with open(bad, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")
    return paths + [bad]


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out_dir")
    parser.add_argument("--tracks", type=int, default=12)
    parser.add_argument("--seed", type=int, default=0)
    a = parser.parse_args()
    for p in generate(a.out_dir, a.tracks, a.seed):
        print(f"wrote {p}")
