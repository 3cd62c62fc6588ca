"""Assemble the results gallery from docs/results/ (run by mkdocs-gen-files).

``docs/gallery.md`` describes each reproduced table and figure with the
published numbers and the command that regenerates it, and includes the
tables themselves with lines of the form ``--8<-- "docs/results/NAME.md"``.
At build time each such line is replaced by the file's text: its headings
(``# ...``) become bold paragraphs, so that the gallery's headings stay its
own, and its relative links are rewritten to point into ``results/``. The
tables are therefore shown as their experiments wrote them, never copied.

A file added to ``docs/results/`` before it has a gallery entry is appended
under its own heading (figures shown, tables included), so that the gallery
always shows every result and a new one never waits for an edit of the
gallery. A missing included file fails the build.
"""

import re
from pathlib import Path

import mkdocs_gen_files

DOCS = Path(__file__).resolve().parents[1] / "docs"
GALLERY = "gallery.md"
INCLUDE = re.compile(r'^--8<-- "docs/results/([^"]+)"\s*$', re.M)
LINK = re.compile(r"(\]\()(?!https?:|#|/|mailto:)([^)\s]+)")


def results_text(name: str) -> str:
    path = DOCS / "results" / name
    if not path.is_file():
        raise FileNotFoundError(f"{GALLERY} includes docs/results/{name}, which does not exist")
    text = path.read_text()
    # Every heading of the included file becomes a bold paragraph: the
    # gallery's headings (and its table of contents) stay its own.
    text = re.sub(r"^#{1,6} (.+?)\s*#*$", r"**\1**", text.strip(), flags=re.M)
    return LINK.sub(r"\1results/\2", text).rstrip() + "\n"


source = (DOCS / GALLERY).read_text()
shown = set(re.findall(r"results/([\w.-]+)", source))
pending = [p for p in sorted((DOCS / "results").iterdir())
           if p.suffix in (".png", ".svg", ".md", ".csv") and p.name != "README.md"
           and p.name not in shown]

text = INCLUDE.sub(lambda m: results_text(m.group(1)), source)
if pending:
    text += ("\n## Results not yet described in the gallery\n\n"
             "Files of `docs/results/` without a gallery entry (published numbers and the "
             "regenerating command) yet.\n")
    for p in pending:
        text += f"\n### {p.name}\n\n"
        if p.suffix in (".png", ".svg"):
            text += f"![{p.stem}](results/{p.name})\n"
        elif p.suffix == ".md":
            text += f"[{p.name}](results/{p.name}):\n\n{results_text(p.name)}"
        else:
            text += f"[{p.name}](results/{p.name})\n"

with mkdocs_gen_files.open(GALLERY, "w") as fd:
    fd.write(text)
