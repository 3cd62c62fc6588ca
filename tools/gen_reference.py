"""Generate the API reference pages of the documentation site (run by mkdocs-gen-files).

One page per public module of ``src/invoc`` (a module is public when no part of
its dotted name starts with an underscore), each rendered by mkdocstrings from
the module's docstrings, and ``reference/SUMMARY.md``, the navigation of the
reference section (read by mkdocs-literate-nav). Modules added later appear
without editing ``mkdocs.yml``.
"""

from pathlib import Path

import mkdocs_gen_files

SRC = Path(__file__).resolve().parents[1] / "src"


def public_modules() -> list[tuple[str, ...]]:
    """Dotted-name parts of every public module and package, sorted, packages first."""
    parts = []
    for path in sorted((SRC / "invoc").rglob("*.py")):
        name = path.relative_to(SRC).with_suffix("").parts
        if name[-1] == "__init__":
            name = name[:-1]
        elif name[-1] == "__main__":
            continue
        if any(p.startswith("_") for p in name):
            continue
        parts.append(name)
    return sorted(parts)


nav = mkdocs_gen_files.Nav()
for name in public_modules():
    dotted = ".".join(name)
    doc_path = Path(*name, "index.md") if (SRC.joinpath(*name) / "__init__.py").exists() \
        else Path(*name).with_suffix(".md")
    nav[name] = doc_path.as_posix()
    with mkdocs_gen_files.open(Path("reference", doc_path), "w") as fd:
        # The module's own heading is the page title (level 1), so that the
        # module is an object of the inventory like its members.
        fd.write(f"::: {dotted}\n    options:\n      show_root_heading: true\n"
                 "      show_root_full_path: true\n      heading_level: 1\n")
    mkdocs_gen_files.set_edit_path(Path("reference", doc_path), SRC.joinpath(*name))

with mkdocs_gen_files.open("reference/SUMMARY.md", "w") as fd:
    fd.writelines(nav.build_literate_nav())
