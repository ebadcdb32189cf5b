"""The body models the training commands fit and train, each with its UV layout.

:func:`load_body` gives a body model (an :class:`~kornia_tpose.body.smpl.SMPL` or an
Anny body), the :class:`~kornia_tpose.texture.obj.UVLayout` its texture maps are laid
out on, and a name for reports: what ``kornia-tpose demo``, ``fit`` and ``train`` and
the benchmarks run with. It lives at the training level because it pairs a body
(``kornia_tpose.body``) with a UV layout (``kornia_tpose.texture``), which the body
package does not import.

Its errors name its own arguments (``kind``, ``smpl_path``, ``uv_obj``); the commands
name their options instead (``--body``, ``--smpl-path``, ``--uv-obj``: see
:func:`~kornia_tpose.training.commands.demo.body_options`).
"""

from __future__ import annotations

import importlib.util
import os
import pickle
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import NamedTuple

import numpy as np
from torch import nn
from tqdm import tqdm

from kornia_tpose.core.check import check_choice
from kornia_tpose.texture.obj import UVLayout, load_uv_obj

__all__ = ["BODY_KINDS", "LoadedBody", "load_body"]

#: The kinds of body :func:`load_body` loads.
BODY_KINDS = ("auto", "anny", "synthetic", "smpl")


class LoadedBody(NamedTuple):
    """A body model with its UV layout and its name (:func:`load_body`'s result).

    A named tuple: ``body, layout, name = load_body(...)`` unpacks it.

    Attributes:
        body: the body model (:class:`~kornia_tpose.body.smpl.SMPL` or the Anny body),
            on the CPU, in float32.
        layout: the :class:`~kornia_tpose.texture.obj.UVLayout` of its mesh (its faces
            are the body's ``faces``, in their order).
        name: what the reports call it (``"Anny"``, ``"synthetic SMPL-layout body"``,
            ``"SMPL (<file name>)"``).
    """

    body: nn.Module
    layout: UVLayout
    name: str


def load_body(
    kind: str = "auto",
    smpl_path: str | os.PathLike[str] | None = None,
    uv_obj: str | os.PathLike[str] | None = None,
    cache: str | os.PathLike[str] | None = None,
) -> LoadedBody:
    """A body model, its UV layout and its name.

    Args:
        kind: ``"synthetic"``: the synthetic SMPL-layout body
            (:func:`~kornia_tpose.body.synthetic.synthetic_smpl`) with its UV map;
            ``"smpl"``: the SMPL model file ``smpl_path`` with the UV map ``uv_obj``;
            ``"anny"``: the Anny body (``pip install kornia-tpose[anny]``, or a
            converted Anny file); ``"auto"``: Anny when it is usable here, else the
            synthetic body (with a note on stderr when Anny is installed but fails to
            load).
        smpl_path: the SMPL model file (``.pkl`` or ``.npz``) of ``kind="smpl"``.
        uv_obj: the UV layout of that model (an ``.obj`` with ``vt`` records, its
            vertices in the model's order) of ``kind="smpl"``.
        cache: the folder where the synthetic body's files are written (its
            ``synthetic_model`` subfolder); by default the parent of
            :func:`~kornia_tpose.training.synthetic.benchmark.default_cache_dir`.

    Returns:
        The :class:`LoadedBody` ``(body, layout, name)``.

    Raises:
        ValueError: on a ``kind`` that is none of :data:`BODY_KINDS` (case matters);
            naming ``smpl_path`` or ``uv_obj``: for ``kind="smpl"`` without both, with
            either of them for another kind (it would not be read), when a file is not
            a model or a UV map (``OSError`` when it is missing or a folder), and when
            the UV map's faces are not the model's, in its order.
        ImportError: naming ``kind``, for ``kind="anny"`` when the Anny body is not
            available (errors loading it propagate).

    Example:
        >>> import tempfile
        >>> body, layout, name = load_body("synthetic", cache=tempfile.mkdtemp())
        >>> name, layout.faces.shape == tuple(body.faces.shape)
        ('synthetic SMPL-layout body', True)
        >>> load_body("SMPL")
        Traceback (most recent call last):
            ...
        ValueError: kind: expected one of ['auto', 'anny', 'synthetic', 'smpl'], got 'SMPL'
    """
    check_choice(kind, BODY_KINDS, "kind")
    if kind == "smpl":
        return _load_smpl(smpl_path, uv_obj)
    for argument, value in (("smpl_path", smpl_path), ("uv_obj", uv_obj)):
        if value is not None:
            raise ValueError(f"{argument}: a file is read only for the SMPL body ('smpl'), "
                             f"got {os.fspath(value)} for the body {kind!r}: ask for 'smpl' "
                             "to load it, or leave the file out")
    if kind in ("auto", "anny"):
        anny = _try_anny(required=kind == "anny")
        if anny is not None:
            return anny
    from kornia_tpose.body.synthetic import synthetic_smpl, write_synthetic_model
    from kornia_tpose.training.synthetic.benchmark import default_cache_dir

    folder = Path(cache if cache is not None else default_cache_dir().parent)
    paths = write_synthetic_model(folder / "synthetic_model")
    return LoadedBody(synthetic_smpl(), load_uv_obj(paths.obj), "synthetic SMPL-layout body")


def _load_smpl(smpl_path: object, uv_obj: object) -> LoadedBody:
    from kornia_tpose.body.smpl import SMPL

    what = {"smpl_path": "an SMPL model file (.pkl or .npz)",
            "uv_obj": "the UV layout (.obj with vt records) of the SMPL model"}
    for argument, value in (("smpl_path", smpl_path), ("uv_obj", uv_obj)):
        if value is None or value == "":
            raise ValueError(f"{argument}: expected {what[argument]} for the SMPL body "
                             f"(kind 'smpl'), got {value!r}")
        path = Path(value)
        if path.is_dir():
            raise IsADirectoryError(f"{argument}: expected {what[argument]}, got {path}, "
                                    "which is a folder")
        if not path.is_file():
            raise FileNotFoundError(f"{argument}: expected {what[argument]}, got {path}, "
                                    "which does not exist")
    with _errors_naming("smpl_path"):
        body = SMPL.from_file(smpl_path)
    with _errors_naming("uv_obj"):
        layout = load_uv_obj(uv_obj)
    faces = body.faces.cpu().numpy()
    if layout.faces.shape != faces.shape or not np.array_equal(layout.faces, faces):
        differ = (f"{len(layout.faces)} faces for the model's {len(faces)}"
                  if layout.faces.shape != faces.shape else
                  "the model's number of faces, but other faces or another order")
        raise ValueError(
            f"uv_obj: expected the UV layout of the SMPL model {Path(smpl_path).name} (its "
            f"faces, in its order), got {Path(uv_obj).name} with {differ}: a UV map of "
            "another mesh, or of this one with its faces reordered")
    return LoadedBody(body, layout, f"SMPL ({Path(smpl_path).name})")


@contextmanager
def _errors_naming(argument: str) -> Iterator[None]:
    """Within the block, an error about the loaders' ``path`` names ``argument``.

    A ``ValueError``, ``OSError`` or ``pickle.UnpicklingError`` (a refused pickle) whose
    message starts with ``"path: "`` is raised again, of the same type where it can be,
    starting with ``"<argument>: "``.
    """
    try:
        yield
    except (ValueError, OSError, pickle.UnpicklingError) as error:
        message = str(error)
        if not message.startswith("path: "):
            raise
        renamed = f"{argument}: {message[len('path: '):]}"
        try:
            again = type(error)(renamed)
        except TypeError:  # a constructor of other arguments
            again = ValueError(renamed) if isinstance(error, ValueError) else OSError(renamed)
        raise again from error


def _try_anny(required: bool) -> LoadedBody | None:
    """The Anny body, or ``None`` when it is not usable here and not ``required``."""
    if importlib.util.find_spec("kornia_tpose.body.anny") is None:
        if required:
            raise ImportError("kind: 'anny' needs kornia_tpose.body.anny, which this "
                              "installation does not have")
        return None
    from kornia_tpose.body import anny as anny_module

    if anny_module.find_converted() is None and importlib.util.find_spec("anny") is None:
        if required:
            raise ImportError("kind: 'anny' needs `pip install kornia-tpose[anny]` (or a "
                              "converted Anny file)")
        return None
    try:
        body = anny_module.anny_body()
    except (ImportError, OSError, RuntimeError, ValueError) as error:
        if required:
            raise
        # on stderr: the stdout of ``kornia-tpose fit`` is its JSON summary
        tqdm.write(f"note: the Anny body is not usable here ({error}); using the synthetic "
                   "body", file=sys.stderr)
        return None
    layout = UVLayout(uv=body.uv.double().numpy(), uv_faces=body.uv_faces.numpy(),
                      faces=body.faces.numpy(), vertices=body.v_template.double().numpy())
    return LoadedBody(body, layout, "Anny")
