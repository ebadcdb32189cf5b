"""One-time conversion of the ``anny`` package's model into a compact ``.npz`` file.

Anny's first construction loads ~600 MakeHuman targets and writes ~800 MB of caches
(``~/.cache/anny``, about two minutes). :func:`convert_anny` runs it once and keeps
what :class:`~kornia_tpose.body.anny.AnnyBody` needs (about 7 MB): the mean-shape
rest mesh, a linear shape space, the rest joints, the skinning weights folded onto
the 24 joints, faces, the UV layout and Anny's keypoint regressor. Later
constructions read this file only (well under two seconds) and do not need ``anny``.

The shape space linearises Anny's six phenotypes (``gender, age, muscle, weight,
height, proportions``, each in ``[0, 1]``) about a young adult: every phenotype at
Anny's default ``0.5`` except the age, at ``2/3`` (Anny's "young" anchor, MakeHuman's 25
years; Anny's own ``0.5`` lies on the steep child-to-adult growth segment, where a
linearisation errs by decimetres). ``beta = 2 * (phenotype - mean)`` and
``v(beta) = v_mean + shapedirs @ beta`` (the rest joints likewise). The directions are
finite differences of step ``1/6`` in phenotype units: central ones -- the exact
derivative where the interpolation is smooth at the mean (gender, height,
proportions), the mean of the two one-sided derivatives where the mean is an anchor
(muscle, weight) -- and for the age the one-sided derivative towards old age (the
adult ageing direction; negative ``beta_age`` extrapolates it and does not reach
Anny's child shapes).
"""

from __future__ import annotations

import os
import sys
import time
import zipfile
import zlib
from pathlib import Path

import numpy as np
import torch

from kornia_tpose.body.anny.tree import ANNY_PARENTS, JOINT_BONES, bone_to_joint
from kornia_tpose.core.files import atomic_write

__all__ = [
    "FORMAT_VERSION",
    "PHENOTYPE_LABELS",
    "MEAN_PHENOTYPES",
    "BLENDER_TO_BODY",
    "ANNY_INSTALL_HINT",
    "cache_dir",
    "converted_path",
    "find_converted",
    "convert_anny",
    "load_converted",
    "betas_to_phenotypes",
    "phenotypes_to_betas",
]

#: Version of the converted file's layout (part of the file name).
FORMAT_VERSION = 1

#: Anny's default phenotypes, in the order of the six shape coefficients.
PHENOTYPE_LABELS = ("gender", "age", "muscle", "weight", "height", "proportions")

#: Rotation from Anny's (Blender) world frame -- metres, z up, facing -y, left at +x --
#: to the library's body frame (y up, facing +z, left at +x): ``x_body = C @ x_anny``.
BLENDER_TO_BODY = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])

#: What to tell a user who has neither ``anny`` nor a converted file.
ANNY_INSTALL_HINT = "pip install kornia-tpose[anny]"

#: The phenotypes of the mean shape (``beta = 0``), in :data:`PHENOTYPE_LABELS` order.
MEAN_PHENOTYPES = (0.5, 2.0 / 3.0, 0.5, 0.5, 0.5, 0.5)

#: Finite-difference step (phenotype units) and the one-sided (forward) phenotypes.
_STEP = 1.0 / 6.0
_FORWARD = ("age",)


def phenotypes_to_betas(phenotypes: torch.Tensor) -> torch.Tensor:
    """Anny phenotypes ``(..., 6)`` to shape coefficients ``2 (p - mean)``.

    Args:
        phenotypes: ``(..., 6)`` phenotypes in the order of :data:`PHENOTYPE_LABELS`.

    Returns:
        ``(..., 6)`` shape coefficients, ``mean`` being :data:`MEAN_PHENOTYPES`.

    Example:
        >>> phenotypes_to_betas(torch.tensor([0.5, 2 / 3, 1.0, 0.5, 0.75, 0.5]))
        tensor([0.0000, 0.0000, 1.0000, 0.0000, 0.5000, 0.0000])
    """
    return 2.0 * (phenotypes - phenotypes.new_tensor(MEAN_PHENOTYPES))


def betas_to_phenotypes(betas: torch.Tensor) -> torch.Tensor:
    """Shape coefficients ``(..., 6)`` to Anny phenotypes ``mean + beta / 2``.

    The inverse of :func:`phenotypes_to_betas`.

    Args:
        betas: ``(..., 6)`` shape coefficients.

    Returns:
        ``(..., 6)`` phenotypes in the order of :data:`PHENOTYPE_LABELS`.

    Example:
        >>> betas_to_phenotypes(torch.tensor([0.0, 0.5, 1.0, 0.0, 0.5, 0.0]))
        tensor([0.5000, 0.9167, 1.0000, 0.5000, 0.7500, 0.5000])
    """
    return betas.new_tensor(MEAN_PHENOTYPES) + 0.5 * betas


def cache_dir() -> Path:
    """The folder of converted files: ``$KORNIA_TPOSE_CACHE``, else the user cache.

    The user cache is ``$XDG_CACHE_HOME/kornia_tpose`` or ``~/.cache/kornia_tpose``.
    """
    env = os.environ.get("KORNIA_TPOSE_CACHE")
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "kornia_tpose"


def converted_path(anny_version: str, folder: str | os.PathLike[str] | None = None) -> Path:
    """The converted file for an ``anny`` version: ``anny_<version>_f<format>.npz``.

    Args:
        anny_version: the ``anny`` package's version.
        folder: the folder of converted files; :func:`cache_dir` when ``None``.

    Returns:
        The path (the file need not exist).
    """
    root = Path(folder) if folder is not None else cache_dir()
    return root / f"anny_{anny_version}_f{FORMAT_VERSION}.npz"


def _installed_anny_version() -> str | None:
    import importlib.metadata

    try:
        return importlib.metadata.version("anny")
    except importlib.metadata.PackageNotFoundError:
        return None


def find_converted(folder: str | os.PathLike[str] | None = None) -> Path | None:
    """The converted file to use, or ``None`` when there is none yet.

    With ``anny`` installed, only the file of the installed version counts; without
    it, the newest converted file of this format in the folder.

    Args:
        folder: the folder of converted files; :func:`cache_dir` when ``None``.

    Returns:
        The converted file's path, or ``None``.
    """
    root = Path(folder) if folder is not None else cache_dir()
    version = _installed_anny_version()
    if version is not None:
        path = converted_path(version, root)
        return path if path.is_file() else None
    candidates = sorted(root.glob(f"anny_*_f{FORMAT_VERSION}.npz"), key=os.path.getmtime)
    return candidates[-1] if candidates else None


def _import_anny():  # noqa: ANN202 - the module object
    try:
        import anny
    except ImportError as error:
        raise ImportError(
            "The Anny body needs the optional 'anny' package the first time (to convert "
            f"its model): {ANNY_INSTALL_HINT}. No converted file was found in "
            f"{cache_dir()} (set KORNIA_TPOSE_CACHE to look elsewhere)."
        ) from error
    return anny


def _rest_state(model, phenotypes: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Anny's rest vertices ``(P, N, 3)`` and bone heads ``(P, 104, 3)`` at phenotypes."""
    with torch.no_grad():
        out = model(phenotype_kwargs=phenotypes)
    return out["rest_vertices"], out["rest_bone_heads"]


def _shape_space(model) -> dict[str, np.ndarray]:
    """Mean rest state and its central-difference directions per unit of beta."""
    k = len(PHENOTYPE_LABELS)
    if list(model.phenotype_labels) != list(PHENOTYPE_LABELS):
        raise ValueError(
            f"anny: expected the phenotypes {list(PHENOTYPE_LABELS)}, got "
            f"{list(model.phenotype_labels)}"
        )
    mean = torch.tensor([MEAN_PHENOTYPES], dtype=torch.float64)
    forward = torch.tensor([label in _FORWARD for label in PHENOTYPE_LABELS])
    steps = _STEP * torch.eye(k, dtype=torch.float64)
    phenotypes = torch.cat([mean, mean + steps, mean - steps * ~forward[:, None]])
    vertices, heads = _rest_state(model, phenotypes)
    bone_index = [list(model.bone_labels).index(b) for b in JOINT_BONES]
    joints = heads[:, bone_index]
    # d/dbeta = d/dphenotype * dphenotype/dbeta = d/dphenotype / 2
    span = _STEP * (2.0 - forward.double())[:, None, None]
    rot = torch.as_tensor(BLENDER_TO_BODY)

    def split(x: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
        x = x @ rot.T
        dirs = 0.5 * (x[1 : k + 1] - x[k + 1 :]) / span
        return x[0].numpy(), dirs.numpy()

    v_mean, shapedirs = split(vertices)
    j_mean, joint_shapedirs = split(joints)
    return {
        "v_template": v_mean,
        "shapedirs": shapedirs,
        "joint_template": j_mean,
        "joint_shapedirs": joint_shapedirs,
    }


def _folded_weights(model, joint_of_bone: list[int]) -> np.ndarray:
    """``(N, 24)`` skinning weights: each bone's weight summed onto its joint."""
    weights = model.vertex_bone_weights.detach().to(torch.float64)
    bones = model.vertex_bone_indices.detach().long()
    joints = torch.as_tensor(joint_of_bone, dtype=torch.long)[bones]
    folded = torch.zeros(weights.shape[0], len(JOINT_BONES), dtype=torch.float64)
    folded.scatter_add_(1, joints, weights)
    return folded.numpy()


def convert_anny(
    folder: str | os.PathLike[str] | None = None, *, progress: bool = True
) -> Path:
    """Build Anny once and write the converted file (see the module docstring).

    Args:
        folder: where to write (the file is :func:`converted_path` of the installed
            ``anny`` version); :func:`cache_dir` when ``None``.
        progress: announce the conversion and show its steps on stderr.

    Returns:
        The written file's path.

    Raises:
        ImportError: when ``anny`` is not installed (the message names
            ``pip install kornia-tpose[anny]``).
    """
    anny = _import_anny()
    from tqdm.auto import tqdm

    from kornia_tpose.body.anny.joints import fit_vertex_regressor

    version = _installed_anny_version() or "unknown"
    target = converted_path(version, folder)
    steps = ["build Anny", "shape space", "skinning weights", "joint regressors", "write"]
    bar = tqdm(total=len(steps), desc="kornia-tpose: converting Anny", disable=not progress,
               file=sys.stderr, unit="step")
    if progress:
        bar.write(
            f"kornia-tpose: converting the Anny body model (anny {version}) once into "
            f"{target}. Anny's own first construction takes about two minutes and "
            "writes ~800 MB of caches (~/.cache/anny or $ANNY_CACHE_DIR).",
            file=sys.stderr,
        )
    start = time.perf_counter()
    bar.set_postfix_str(steps[0])
    model = anny.Anny()
    bar.update()
    bar.set_postfix_str(steps[1])
    arrays = _shape_space(model)
    bar.update()
    bar.set_postfix_str(steps[2])
    labels = list(model.bone_labels)
    joint_of_bone = bone_to_joint(labels, list(model.bone_parents))
    missing = sorted(set(range(len(JOINT_BONES))) - set(joint_of_bone))
    if missing:
        names = [JOINT_BONES[j] for j in missing]
        raise ValueError(f"anny: the rig lacks the driven bones {names}")
    arrays["lbs_weights"] = _folded_weights(model, joint_of_bone)
    arrays["faces"] = model.faces.detach().cpu().numpy().astype(np.int64)
    arrays["uv"] = model.texture_coordinates.detach().cpu().numpy().astype(np.float64)
    arrays["uv_faces"] = (
        model.face_texture_coordinate_indices.detach().cpu().numpy().astype(np.int64)
    )
    bar.update()
    bar.set_postfix_str(steps[3])
    keypoints = anny.KeypointsRegressor.coco(model)
    arrays["keypoint_regressor"] = keypoints.regression_weights.detach().numpy()
    arrays["keypoint_names"] = np.array(keypoints.labels)
    arrays["smpl24_regressor"] = fit_vertex_regressor(arrays)
    bar.update()
    bar.set_postfix_str(steps[4])
    arrays.update(
        parents=np.array(ANNY_PARENTS, dtype=np.int64),
        bone_labels=np.array(labels),
        bone_parents=np.array(model.bone_parents, dtype=np.int64),
        bone_to_joint=np.array(joint_of_bone, dtype=np.int64),
        phenotype_labels=np.array(PHENOTYPE_LABELS),
        mean_phenotypes=np.array(MEAN_PHENOTYPES),
        anny_version=np.array(version),
        format_version=np.array(FORMAT_VERSION),
    )
    target.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(target) as handle:
        np.savez_compressed(handle, **arrays)
    bar.update()
    bar.close()
    if progress:
        print(
            f"kornia-tpose: Anny converted in {time.perf_counter() - start:.0f} s "
            f"({target.stat().st_size / 1e6:.1f} MB).",
            file=sys.stderr,
        )
    return target


def load_converted(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Read a converted file into a dict of arrays (checking its format version).

    Args:
        path: the converted ``.npz`` file.

    Returns:
        The arrays by name, read without pickles.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ValueError: the file is damaged (not a readable ``.npz``: truncated, a bad
            CRC, ...) or of another format version; the message names it and says to
            delete it, so that the next use converts again; ``path`` is a folder.
        PermissionError: the file cannot be read.
    """
    path = Path(path)
    if not path.is_file():
        if path.is_dir():
            raise ValueError(f"path: expected a converted Anny file, got {path}, which is "
                             "a folder")
        raise FileNotFoundError(f"path: converted Anny file {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
    except PermissionError as error:
        raise PermissionError(f"path: cannot read the converted Anny file {path} "
                              f"({error.strerror})") from None
    except (zipfile.BadZipFile, zlib.error, EOFError, ValueError, OSError, KeyError, TypeError,
            AttributeError) as error:
        raise ValueError(
            f"path: {path} is a damaged converted Anny file ({type(error).__name__}: "
            f"{error}); delete it to convert again"
        ) from None
    found = int(arrays.get("format_version", -1))
    if found != FORMAT_VERSION:
        raise ValueError(
            f"path: {path} has format version {found}, expected {FORMAT_VERSION}; "
            "delete it to convert again"
        )
    return arrays
