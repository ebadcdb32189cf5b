"""Fail the HTML build when a page loads a script, stylesheet, font or image from the network.

The documentation must read the same without network (math included, see
``mathml.py``). After each HTML build every page and stylesheet of the output is
scanned; an external resource is a build warning (an error with ``-W``) naming the
file and the URL. Plain links (``<a href="https://...">``) are not resources and are
allowed.
"""

from __future__ import annotations

import re
from html.parser import HTMLParser
from pathlib import Path

from sphinx.application import Sphinx
from sphinx.util import logging

logger = logging.getLogger(__name__)

#: The tags and attributes through which a page loads something.
RESOURCE_ATTRIBUTES = {
    "script": ("src",),
    "link": ("href",),  # stylesheets, fonts, icons, preloads (not <a>)
    "img": ("src", "srcset"),
    "source": ("src", "srcset"),
    "iframe": ("src",),
    "embed": ("src",),
    "object": ("data",),
    "audio": ("src",),
    "video": ("src", "poster"),
}
_EXTERNAL = re.compile(r"^\s*(?:[a-z][a-z0-9+.-]*:)?//", re.IGNORECASE)
_CSS_URL = re.compile(r"""(?:url\(\s*['"]?|@import\s+['"])([^'")\s]+)""", re.IGNORECASE)


class _ResourceParser(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.urls: list[str] = []
        self._in_style = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self._in_style = tag == "style"
        for name, value in attrs:
            if value is None:
                continue
            if name in RESOURCE_ATTRIBUTES.get(tag, ()):
                self.urls.extend(part.split()[0] for part in value.split(",") if part.strip())
            if name == "style":
                self.urls.extend(_CSS_URL.findall(value))

    def handle_endtag(self, tag: str) -> None:
        if tag == "style":
            self._in_style = False

    def handle_data(self, data: str) -> None:
        if self._in_style:
            self.urls.extend(_CSS_URL.findall(data))


def external_resources(outdir: str | Path) -> list[tuple[str, str]]:
    """``(file, url)`` for every resource of the built site that is fetched from a host.

    Scans ``*.html`` (the tags of :data:`RESOURCE_ATTRIBUTES`, ``style`` attributes and
    ``<style>`` blocks) and ``*.css`` (``url(...)`` and ``@import``) under ``outdir``.
    """
    outdir = Path(outdir)
    found = []
    for path in sorted(outdir.rglob("*")):
        if path.suffix == ".html":
            parser = _ResourceParser()
            parser.feed(path.read_text(encoding="utf-8", errors="replace"))
            urls = parser.urls
        elif path.suffix == ".css":
            urls = _CSS_URL.findall(path.read_text(encoding="utf-8", errors="replace"))
        else:
            continue
        found.extend((str(path.relative_to(outdir)), url) for url in urls
                     if _EXTERNAL.match(url))
    return found


def _check(app: Sphinx, exception: Exception | None) -> None:
    if exception is not None or app.builder.format != "html":
        return
    for file, url in external_resources(app.outdir):
        logger.warning("%s loads %s from the network (the docs must work offline)", file, url)


def setup(app: Sphinx) -> dict[str, bool]:
    app.connect("build-finished", _check)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
