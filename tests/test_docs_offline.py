"""The documentation reads offline: math as MathML at build time, and a build that fails on
any resource fetched from the network (docs/_ext/mathml.py, docs/_ext/offline_check.py)."""

import textwrap
from pathlib import Path

import pytest

EXT = Path(__file__).resolve().parents[1] / "docs" / "_ext"


@pytest.fixture
def offline_check(monkeypatch):
    monkeypatch.syspath_prepend(str(EXT))
    import offline_check

    return offline_check


def test_external_resources_finds_scripts_styles_fonts_images(offline_check, tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "index.html").write_text(textwrap.dedent("""\
        <html><head>
        <script src="_static/local.js"></script>
        <script src="https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js"></script>
        <link rel="stylesheet" href="//fonts.example.org/font.css">
        <link rel="stylesheet" href="_static/furo.css">
        <style>body { background: url("http://example.org/bg.png") }</style>
        </head><body>
        <a href="https://github.com/some/project">a plain link is fine</a>
        <img src="_static/figure.png" srcset="_static/a.png 1x, https://example.org/b.png 2x">
        <div style="background-image: url(https://example.org/c.png)"></div>
        </body></html>
        """))
    (tmp_path / "sub" / "theme.css").write_text(
        '@import "https://example.org/more.css";\n.x { src: url(fonts/local.woff2) }\n')
    found = offline_check.external_resources(tmp_path)
    assert found == [
        ("index.html", "https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js"),
        ("index.html", "//fonts.example.org/font.css"),
        ("index.html", "http://example.org/bg.png"),
        ("index.html", "https://example.org/b.png"),
        ("index.html", "https://example.org/c.png"),
        ("sub/theme.css", "https://example.org/more.css"),
    ]


def _build(tmp_path: Path, page: str) -> tuple[int, str, Path]:
    pytest.importorskip("sphinx")
    pytest.importorskip("latex2mathml")
    from sphinx.cmd.build import build_main

    src, out = tmp_path / "src", tmp_path / "out"
    src.mkdir()
    (src / "conf.py").write_text(textwrap.dedent(f"""\
        import sys
        sys.path.insert(0, {str(EXT)!r})
        extensions = ["mathml", "offline_check"]
        html_math_renderer = "mathml"
        """))
    (src / "index.rst").write_text(textwrap.dedent(page))
    warnings = tmp_path / "warnings.txt"
    status = build_main(["-W", "-q", "-b", "html", "-w", str(warnings), str(src), str(out)])
    return status, warnings.read_text(), out


def test_math_is_mathml_in_the_page(tmp_path):
    status, warnings, out = _build(tmp_path, r"""
        Title
        =====

        Inline :math:`\pi r^2` and a block:

        .. math::
           :label: loss

           L = \frac{\sum_b c_b}{C}

           \lVert x \rVert_1
        """)
    assert status == 0, warnings
    page = (out / "index.html").read_text()
    assert page.count("<math") == 3  # inline, and one per equation of the block
    assert '<math xmlns="http://www.w3.org/1998/Math/MathML" display="inline">' in page
    assert page.count('display="block"') == 2
    assert "<mfrac>" in page and "<msup><mi>r</mi><mn>2</mn></msup>" in page
    assert '<span class="eqno">(1)</span>' in page
    assert "\\frac" not in page and "mathjax" not in page.lower()
    assert "tex-chtml" not in page


def test_a_page_that_loads_a_script_from_the_network_fails_the_build(tmp_path):
    status, warnings, _ = _build(tmp_path, """
        Title
        =====

        .. raw:: html

           <script src="https://cdn.example.org/tracker.js"></script>
        """)
    assert status != 0
    assert "index.html loads https://cdn.example.org/tracker.js from the network" in warnings


def test_math_that_cannot_be_converted_names_its_source(tmp_path):
    status, warnings, _ = _build(tmp_path, r"""
        Title
        =====

        .. math::

           \frac{1}{
        """)
    assert status != 0
    assert "index.rst" in warnings and "cannot convert the math" in warnings


def test_the_project_docs_use_the_offline_renderer():
    conf = (EXT.parent / "conf.py").read_text()
    assert '"mathml"' in conf and '"offline_check"' in conf
    assert 'html_math_renderer = "mathml"' in conf
    assert "sphinx.ext.mathjax" not in conf
