"""A griffe extension: the reStructuredText bits of invoc's docstrings, as Markdown.

The docstrings are numpydoc, read by mkdocstrings as Markdown. A few use
reStructuredText that Markdown would show verbatim; they are rewritten when
griffe loads each object (the source is untouched):

* ``.. math::`` blocks become display math ``\\[ ... \\]`` and ``:math:`x```
  becomes ``\\(x\\)``, both typeset by MathJax (pymdownx.arithmatex);
* cross-reference roles (``:func:`~invoc.fit```, ``:class:`...```, ...)
  become inline code of their target (the last part only with ``~``).
"""

from __future__ import annotations

import re

import griffe

ROLE = re.compile(r":(?:py:)?(?:func|class|meth|mod|data|attr|exc|obj|const|ref|term):`(~?)([^`]+)`")
INLINE_MATH = re.compile(r":math:`([^`]+)`")


def _role(match: re.Match) -> str:
    tilde, target = match.groups()
    target = target.strip()
    if "<" in target and target.endswith(">"):       # :ref:`text <label>`
        target = target[: target.index("<")].strip()
    return f"`{target.rsplit('.', 1)[-1] if tilde else target}`"


def _math_blocks(text: str) -> str:
    lines, out, i = text.split("\n"), [], 0
    while i < len(lines):
        m = re.fullmatch(r"(\s*)\.\. math::\s*(.*)", lines[i])
        if not m:
            out.append(lines[i])
            i += 1
            continue
        indent, inline = m.group(1), m.group(2).strip()
        body, i = ([inline] if inline else []), i + 1
        while i < len(lines) and (not lines[i].strip()
                                  or len(lines[i]) - len(lines[i].lstrip()) > len(indent)):
            body.append(lines[i].strip())
            i += 1
        # Equations separated by blank lines: one display, one line each.
        equations, current = [], []
        for b in body + [""]:
            if b:
                current.append(b)
            elif current:
                equations.append(current)
                current = []
        if len(equations) > 1:
            content = [r"\begin{gathered}"]
            for j, eq in enumerate(equations):
                content += eq[:-1] + [eq[-1] + (r" \\" if j < len(equations) - 1 else "")]
            content.append(r"\end{gathered}")
        else:
            content = equations[0] if equations else []
        out += [f"{indent}\\[", *(f"{indent}{c}" for c in content), f"{indent}\\]", ""]
    return "\n".join(out)


def markdown_of(text: str) -> str:
    text = _math_blocks(text)
    text = INLINE_MATH.sub(lambda m: f"\\({m.group(1)}\\)", text)
    return ROLE.sub(_role, text)


class RstToMarkdown(griffe.Extension):
    def on_instance(self, *, obj: griffe.Object, **kwargs) -> None:
        if obj.docstring is not None:
            obj.docstring.value = markdown_of(obj.docstring.value)
