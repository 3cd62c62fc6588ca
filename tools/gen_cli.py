"""Generate the command-line reference page (run by mkdocs-gen-files).

``cli.md`` holds ``invoc --help``, every subcommand's ``--help`` and the
experiment registry, taken from the argument parser itself
(:func:`invoc.cli.build_parser`) and from :data:`invoc.experiments.EXPERIMENTS`,
so the page lists exactly what the command accepts.
"""

import argparse
import os
import sys
from pathlib import Path

import mkdocs_gen_files

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from invoc.cli import build_parser  # noqa: E402
from invoc.experiments import EXPERIMENTS  # noqa: E402

os.environ["COLUMNS"] = "88"   # argparse wraps the help text to the terminal's width
parser = build_parser()
subcommands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))

with mkdocs_gen_files.open("cli.md", "w") as fd:
    fd.write("# Command line\n\n"
             "`python3 -m invoc COMMAND ...` (or `invoc COMMAND ...` once installed). This "
             "page is generated from the argument parser at every build. Problem files, "
             "data files and examples: [Observations and the command line](observations.md); "
             "the experiments: [Results gallery](gallery.md).\n\n")
    fd.write(f"```text\n{parser.format_help()}```\n")
    for name, sub in subcommands.choices.items():
        fd.write(f"\n## `invoc {name}`\n\n```text\n{sub.format_help()}```\n")
        if name == "experiment":
            fd.write("\nThe experiments (`invoc experiment --list`):\n\n"
                     "| name | what |\n| --- | --- |\n")
            for exp, spec in EXPERIMENTS.items():
                fd.write(f"| `{exp}` | {spec.description} |\n")
