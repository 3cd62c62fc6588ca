"""Complete the results gallery with what docs/results/ holds (run by mkdocs-gen-files).

``docs/gallery.md`` describes each reproduced table and figure with the
published numbers and the command that regenerates it. A file added to
``docs/results/`` before it has such an entry is appended here, under its
own heading (figures shown, tables linked), so that the gallery always
shows every result and a new one never waits for an edit of the gallery.
"""

from pathlib import Path

import mkdocs_gen_files

DOCS = Path(__file__).resolve().parents[1] / "docs"
GALLERY = "gallery.md"

text = (DOCS / GALLERY).read_text()
pending = [p for p in sorted((DOCS / "results").iterdir())
           if p.suffix in (".png", ".svg", ".md", ".csv") and p.name != "README.md"
           and f"results/{p.name}" not in text]

if pending:
    with mkdocs_gen_files.open(GALLERY, "a") as fd:
        fd.write("\n## Results not yet described in the gallery\n\n"
                 "Files of `docs/results/` without a gallery entry (published numbers and "
                 "the regenerating command) yet.\n")
        for p in pending:
            fd.write(f"\n### {p.name}\n\n")
            if p.suffix in (".png", ".svg"):
                fd.write(f"![{p.stem}](results/{p.name})\n")
            elif p.suffix == ".md":
                # Linked, not included: its relative links are relative to results/.
                fd.write(f"[{p.name}](results/{p.name})\n")
            else:
                fd.write(f"[{p.name}](results/{p.name})\n")
