"""Compare two experiment runs field by field (e.g. ``--jobs 2`` against ``--backend dask``).

Usage::

    python tools/compare_runs.py OUT_A OUT_B [--experiment table-2.1]

Reads both ``OUT/results.sqlite`` stores and compares, for every unit of
every configuration present in either, every field of its stored record:
units present in one store only, and fields that differ, are listed; numbers
are compared exactly and their largest relative difference is printed.
Fields that measure time (``elapsed``, ``finished_at`` and any record field
whose name contains ``time`` or is ``computation``) are expected to differ
and are reported separately.  Then the Markdown tables ``OUT/*.md`` are
compared line by line; lines whose first cell mentions computation or time
are the timing rows.  Exit status 0 when everything but timing agrees.  ``--common-only``
compares just the units both stores hold (for runs not yet finished).
"""

from __future__ import annotations

import argparse
import glob
import json
import math
import os
import sqlite3
import sys


def _timing(name: str) -> bool:
    name = name.lower()
    return "time" in name or name.startswith("computation") or name in ("elapsed", "finished_at")


def _units(path: str, experiment: str | None) -> dict:
    con = sqlite3.connect(f"file:{os.path.join(path, 'results.sqlite')}?mode=ro", uri=True)
    rows = con.execute("SELECT experiment, config_hash, unit, status, reason, record, elapsed "
                       "FROM units").fetchall()
    con.close()
    out = {}
    for exp, chash, unit, status, reason, record, elapsed in rows:
        if experiment is None or exp == experiment:
            rec = json.loads(record)
            rec.update({"status": status, "reason": reason, "elapsed": elapsed})
            out[(exp, chash, unit)] = rec
    return out


def _flatten(value, prefix=""):
    """Nested lists and dicts -> {path: scalar}."""
    if isinstance(value, dict):
        items = value.items()
    elif isinstance(value, list):
        items = enumerate(value)
    else:
        yield prefix, value
        return
    for key, item in items:
        yield from _flatten(item, f"{prefix}[{key}]" if prefix else str(key))


def _same(a, b) -> tuple[bool, float]:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not (
            isinstance(a, bool) or isinstance(b, bool)):
        if (isinstance(a, float) and math.isnan(a)) and (isinstance(b, float) and math.isnan(b)):
            return True, 0.0
        if a == b:
            return True, 0.0
        scale = max(abs(a), abs(b))
        return False, abs(a - b) / scale if scale else math.inf
    return a == b, 0.0


def compare(a_dir: str, b_dir: str, experiment: str | None = None,
            common_only: bool = False) -> int:
    A, B = _units(a_dir, experiment), _units(b_dir, experiment)
    problems = 0
    only_a, only_b = sorted(set(A) - set(B)), sorted(set(B) - set(A))
    for side, keys in (("A", only_a), ("B", only_b)):
        for key in keys:
            if not common_only:
                print(f"unit only in {side}: {key}")
                problems += 1
    common = sorted(set(A) & set(B))
    fields = timing = 0
    worst = 0.0
    for key in common:
        fa, fb = dict(_flatten(A[key])), dict(_flatten(B[key]))
        for name in sorted(set(fa) | set(fb)):
            if _timing(name.split("[")[0]):
                timing += 1
                continue
            fields += 1
            if name not in fa or name not in fb:
                print(f"{key[2]}: field {name} only in {'A' if name in fa else 'B'}")
                problems += 1
                continue
            ok, rel = _same(fa[name], fb[name])
            if not ok:
                worst = max(worst, rel)
                print(f"{key[2]}: {name}: {fa[name]!r} vs {fb[name]!r}")
                problems += 1
    print(f"{len(common)} units in both ({len(only_a)} only in A, {len(only_b)} only in B); "
          f"{fields} fields compared, {problems} differences (largest relative difference "
          f"{worst:.1e}); {timing} timing fields not compared")
    for path_a in [] if common_only else sorted(glob.glob(os.path.join(a_dir, "*.md"))):
        path_b = os.path.join(b_dir, os.path.basename(path_a))
        if not os.path.exists(path_b):
            print(f"{os.path.basename(path_a)}: only in A")
            problems += 1
            continue
        la, lb = open(path_a).read().splitlines(), open(path_b).read().splitlines()
        differ = [(x, y) for x, y in zip(la, lb) if x != y]
        timing_rows = [d for d in differ if _timing(d[0].split("|")[1] if "|" in d[0] else "")
                       or "computation" in d[0].lower()]
        other = [d for d in differ if d not in timing_rows]
        if len(la) != len(lb):
            other.append((f"{len(la)} lines", f"{len(lb)} lines"))
        for x, y in other:
            print(f"{os.path.basename(path_a)}:\n  A: {x}\n  B: {y}")
        problems += len(other)
        print(f"{os.path.basename(path_a)}: {len(la)} lines, {len(other)} differ outside "
              f"the {len(timing_rows)} timing rows")
    return 0 if problems == 0 else 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--experiment")
    ap.add_argument("--common-only", action="store_true",
                    help="compare the units both runs finished (runs still going or "
                         "stopped); skip the tables")
    args = ap.parse_args(argv)
    return compare(args.a, args.b, args.experiment, args.common_only)


if __name__ == "__main__":
    sys.exit(main())
