"""The ``invoc`` command line.

Each subcommand lives in its own module with two functions:
``add_parser(subparsers)`` and ``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

__all__ = ["main"]

#: subcommand -> module (relative to this package)
SUBCOMMANDS = {
    "demo": ".demo",
    "experiment": ".experiment",
    "fit": ".fit",
    "predict": ".predict",
    "walking": ".walking",
}


def build_parser() -> argparse.ArgumentParser:
    from .. import __version__
    parser = argparse.ArgumentParser(
        prog="invoc", description="Inverse optimal control for continuous-time systems.")
    parser.add_argument("--version", action="version", version=f"invoc {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module in SUBCOMMANDS.items():
        mod = importlib.import_module(module, __name__)
        p = mod.add_parser(sub)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except (ValueError, TypeError) as exc:
        # Bad input of every kind (arguments, files, options) is a ValueError
        # or TypeError naming what is wrong: a message and exit status 2.
        print(f"invoc {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # 128 + SIGINT, the shell's convention; outputs are written only at the
        # end (results, tables) or per finished unit (experiment stores).
        print(f"invoc {args.command}: interrupted; nothing written for the unfinished work",
              file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
