"""Math as MathML, converted at build time: the pages need no script and no network.

``sphinx.ext.mathjax`` leaves the LaTeX in the page for MathJax to typeset in the
browser, from a CDN: offline, the reader sees raw LaTeX. This renderer converts each
``:math:`` role and ``.. math::`` block with ``latex2mathml`` while Sphinx writes the
page; browsers draw MathML natively (MathML Core: Firefox, Chromium >= 109, Safari).
LaTeX that ``latex2mathml`` cannot convert fails the build, naming the source.
"""

from __future__ import annotations

import html

from docutils import nodes
from latex2mathml.converter import convert
from sphinx.application import Sphinx
from sphinx.errors import ExtensionError


def _mathml(node: nodes.Element, latex: str, display: str) -> str:
    try:
        return convert(latex, display=display)
    except Exception as error:  # latex2mathml raises many types
        where = f"{node.source}:{node.line}" if node.source else "a docstring"
        raise ExtensionError(f"{where}: cannot convert the math {latex!r} to MathML: "
                             f"{error}") from error


def visit_math(self, node: nodes.Element) -> None:
    self.body.append(f'<span class="math">{_mathml(node, node.astext(), "inline")}</span>')
    raise nodes.SkipNode


def visit_displaymath(self, node: nodes.Element) -> None:
    # blank lines separate equations, as for sphinx.ext.mathjax
    parts = [p for p in node.astext().split("\n\n") if p.strip()]
    self.body.append(self.starttag(node, "div", CLASS="math"))
    if node.get("number"):
        number = html.escape(str(node["number"]))
        self.body.append(f'<span class="eqno">({number})</span>')
    self.body.extend(_mathml(node, part, "block") for part in parts)
    self.body.append("</div>\n")
    raise nodes.SkipNode


def setup(app: Sphinx) -> dict[str, bool]:
    app.add_html_math_renderer("mathml", (visit_math, None), (visit_displaymath, None))
    return {"parallel_read_safe": True, "parallel_write_safe": True}
