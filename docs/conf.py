"""Sphinx configuration for kornia-tpose (built with ``-W``: warnings are errors)."""

import os
import sys

sys.path.insert(0, os.path.abspath(".."))
sys.path.insert(0, os.path.abspath("_ext"))  # mathml, offline_check

import kornia_tpose  # noqa: E402

project = "kornia-tpose"
author = "kornia-tpose developers"
copyright = "2026, kornia-tpose developers"
release = kornia_tpose.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
    "mathml",  # math converted to MathML at build time: no MathJax, no CDN
    "offline_check",  # the build fails if a page loads anything from the network
    "reexports",  # kornia_tpose.models.PoseRegressor -> kornia_tpose.models.regressor...
]
html_math_renderer = "mathml"

# No network: no intersphinx; references to torch / kornia objects stay plain text.
nitpicky = True
nitpick_ignore_regex = [
    (r"py:.*", r"(torch|nn|numpy|np|collections|pathlib|os|typing|kornia|torchmetrics|"
     r"matplotlib|pytorch_lightning|lightning|trimesh|open3d|cv2|concurrent|argparse|"
     r"dataclasses|enum|io|threading|weakref|types|abc|builtins|_pickle)(\..*)?"),
    # private classes that appear in signatures and bases
    (r"py:.*", r".*\._[A-Za-z]\w*"),
    # type aliases shown by name in the signatures (Literal / Union aliases) and the
    # standard types autodoc prints unqualified
    (r"py:class", r"(Penalty|PairMode|Reduction|Root|Alignment|PoseType|Rot6dLayout|Path|"
     r"Figure)"),
]
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]
templates_path: list[str] = []

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "show-inheritance": True}
# open3d needs the system library libusb-1.0-0 to import; the API pages do not.
autodoc_mock_imports = ["open3d"]

napoleon_google_docstring = True
napoleon_numpy_docstring = False
# Dataclass fields are documented in "Attributes:" sections; render them as
# :ivar: fields so that they do not clash with the attributes autodoc finds.
napoleon_use_ivar = True
napoleon_custom_sections = [("Convention", "notes_style")]

html_theme = "furo"
html_title = f"kornia-tpose {release}"
