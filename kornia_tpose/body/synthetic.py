"""A procedurally generated humanoid in the exact layout of the official SMPL files.

The real SMPL model cannot be redistributed, so tests, docs and the demo use this
**synthetic** body: a person-like mesh (head with a nose, torso, arms with flat hands,
legs with feet) built from smooth tubes, rigged to SMPL's 24-joint kinematic tree, with
random but smooth shape and pose blend shapes. It is *not* SMPL: its vertices, faces,
weights and blend shapes are made up, only the file layout and the kinematic tree are
SMPL's. :func:`write_synthetic_model` writes it as an official-style ``.pkl`` (a
Python-2 latin-1 pickle holding ``chumpy``-style objects and a scipy sparse
``J_regressor``), as an ``.npz`` like the common converters write, and as a UV ``.obj``
with seams; :func:`synthetic_smpl` returns it as an :class:`~kornia_tpose.body.smpl.SMPL`.

Convention:
    Body frame of SMPL: metres, y up, the body faces +z, its left side is at +x; the
    rest pose is the T-pose (arms along +-x). Faces are counter-clockwise seen from
    outside. UV ``(u, v)`` has its origin at the bottom-left (OBJ convention); every
    body part has its own rectangle in the atlas, cut along a seam line, so the ``.obj``
    has more texture vertices than vertices. Deterministic for a given ``seed``.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from scipy import sparse
from scipy.interpolate import PchipInterpolator

from kornia_tpose.body.joints import h36m_regressor_from_smpl
from kornia_tpose.body.official_pkl import official_pkl_bytes
from kornia_tpose.body.smpl import SMPL, SMPL_JOINT_NAMES
from kornia_tpose.core.files import atomic_write

__all__ = [
    "SyntheticModelPaths",
    "SMPL_PARENTS",
    "synthetic_smpl_arrays",
    "synthetic_uv",
    "write_synthetic_model",
    "synthetic_smpl",
]

#: The parent of each of SMPL's 24 joints (``-1`` for the pelvis).
SMPL_PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21)
_J = {name: i for i, name in enumerate(SMPL_JOINT_NAMES)}
_GENDERS = {  # height, shoulder width, hip width, girth
    "neutral": (0.97, 0.97, 1.03, 1.0),
    "male": (1.0, 1.02, 0.98, 1.04),
    "female": (0.93, 0.92, 1.09, 0.95),
}
_GENDER_SEED = {"neutral": 0, "male": 1, "female": 2}


@dataclass(frozen=True)
class SyntheticModelPaths:
    """The files written by :func:`write_synthetic_model`.

    Attributes:
        pkl: the official-style pickle (``chumpy`` objects, sparse ``J_regressor``).
        npz: the same arrays as a plain ``.npz`` (dense ``J_regressor``).
        obj: the template mesh with UV coordinates (``v``, ``vt``, ``f v/vt``).
        h36m_regressor: an approximate 17-joint Human3.6M regressor ``(17, N)`` ``.npy``
            (see :func:`kornia_tpose.body.joints.h36m_regressor_from_smpl`).
    """

    pkl: Path
    npz: Path
    obj: Path
    h36m_regressor: Path


@dataclass
class _Tube:
    """A closed tube through control points: ring centres, two radii, per-joint weights."""

    name: str
    centres: list[tuple[float, float, float]]
    radii: list[tuple[float, float]]
    weights: list[dict[str, float]]
    seam_axis: tuple[float, float, float]
    rings: int
    segments: int


def _parts(gender: str) -> list[_Tube]:
    """The body parts of the synthetic humanoid (left limbs; the right ones are mirrored)."""
    h, sw, hw, g = _GENDERS[gender]
    back, down = (0.0, 0.0, -1.0), (0.0, -1.0, 0.0)
    y = lambda v: v * h  # noqa: E731
    torso = _Tube(
        "torso",
        [(0, y(-0.345), 0), (0, y(-0.32), -0.005), (0, y(-0.22), -0.01), (0, y(-0.12), 0),
         (0, y(-0.02), 0.005), (0, y(0.07), 0.01), (0, y(0.17), 0.005), (0, y(0.24), -0.01),
         (0, y(0.29), -0.01), (0, y(0.31), -0.01)],
        [(0.04, 0.06), (0.085, 0.135 * hw), (0.105 * g, 0.165 * hw), (0.1 * g, 0.15 * g),
         (0.095 * g, 0.14 * g), (0.1 * g, 0.145 * g), (0.11 * g, 0.16 * sw), (0.1, 0.17 * sw),
         (0.07, 0.1), (0.045, 0.055)],
        [{"pelvis": 1}, {"pelvis": 1}, {"pelvis": 1}, {"pelvis": 0.5, "spine1": 0.5},
         {"spine1": 0.7, "spine2": 0.3}, {"spine2": 1}, {"spine3": 1}, {"spine3": 1},
         {"spine3": 0.5, "neck": 0.5}, {"neck": 1}],
        back, 40, 32,
    )
    head = _Tube(
        "head",
        [(0, y(0.27), -0.01), (0, y(0.33), -0.01), (0, y(0.37), 0.0), (0, y(0.42), 0.012),
         (0, y(0.48), 0.012), (0, y(0.54), 0.0), (0, y(0.572), -0.005)],
        [(0.05, 0.05), (0.055, 0.055), (0.07, 0.065), (0.1, 0.082), (0.104, 0.088),
         (0.08, 0.07), (0.02, 0.018)],
        [{"neck": 1}, {"neck": 1}, {"neck": 0.5, "head": 0.5}, {"head": 1}, {"head": 1},
         {"head": 1}, {"head": 1}],
        back, 32, 28,
    )
    ay = y(0.25)
    ax = [0.06, 0.12, 0.18, 0.26, 0.36, 0.44, 0.52, 0.63, 0.70, 0.74, 0.80, 0.86, 0.885]
    arm = _Tube(
        "left_arm",
        [((x - 0.18) * h + 0.18 * sw, ay, -0.02) for x in ax],
        [(0.045, 0.045), (0.055, 0.055), (0.055 * g, 0.058 * g), (0.05 * g, 0.05 * g),
         (0.042 * g, 0.042 * g), (0.037, 0.037), (0.036 * g, 0.036 * g), (0.03, 0.03),
         (0.022, 0.03), (0.016, 0.045), (0.014, 0.045), (0.01, 0.035), (0.005, 0.008)],
        [{"left_collar": 1}, {"left_collar": 1}, {"left_collar": 0.4, "left_shoulder": 0.6},
         {"left_shoulder": 1}, {"left_shoulder": 1}, {"left_shoulder": 0.5, "left_elbow": 0.5},
         {"left_elbow": 1}, {"left_elbow": 1}, {"left_elbow": 0.5, "left_wrist": 0.5},
         {"left_wrist": 1}, {"left_wrist": 0.5, "left_hand": 0.5}, {"left_hand": 1},
         {"left_hand": 1}],
        down, 48, 14,
    )
    lx = 0.09 * hw
    ly = [-0.20, -0.29, -0.38, -0.55, -0.67, -0.78, -0.95, -1.05, -1.09]
    leg = _Tube(
        "left_leg",
        [(lx + 0.01 * (-0.2 - v) / 0.89, y(v), -0.01 if v == -0.78 else 0.0) for v in ly],
        [(0.07, 0.07), (0.085 * g, 0.08 * g), (0.08 * g, 0.078 * g), (0.062 * g, 0.062 * g),
         (0.05, 0.05), (0.052 * g, 0.05 * g), (0.038, 0.036), (0.032, 0.03), (0.03, 0.028)],
        [{"pelvis": 1}, {"pelvis": 0.5, "left_hip": 0.5}, {"left_hip": 1}, {"left_hip": 1},
         {"left_hip": 0.5, "left_knee": 0.5}, {"left_knee": 1}, {"left_knee": 1},
         {"left_knee": 0.5, "left_ankle": 0.5}, {"left_ankle": 1}],
        back, 40, 18,
    )
    fz = [-0.07, -0.04, 0.03, 0.09, 0.15, 0.185]
    fy = [-1.095, -1.095, -1.1, -1.105, -1.11, -1.115]
    foot = _Tube(
        "left_foot",
        [(lx + 0.01, y(b), a * h) for a, b in zip(fz, fy)],
        [(0.03, 0.035), (0.035, 0.04), (0.03, 0.045), (0.022, 0.048), (0.017, 0.045),
         (0.008, 0.02)],
        [{"left_ankle": 1}, {"left_ankle": 1}, {"left_ankle": 1},
         {"left_ankle": 0.5, "left_foot": 0.5}, {"left_foot": 1}, {"left_foot": 1}],
        down, 14, 12,
    )
    mirrored = []
    for part in (arm, leg, foot):
        mirrored.append(_Tube(
            part.name.replace("left", "right"),
            [(-x, yy, z) for x, yy, z in part.centres],
            part.radii,
            [{k.replace("left", "right"): v for k, v in w.items()} for w in part.weights],
            part.seam_axis, part.rings, part.segments,
        ))
    return [torso, head, arm, mirrored[0], leg, mirrored[1], foot, mirrored[2]]


def _build_tube(part: _Tube) -> dict[str, np.ndarray]:
    """Vertices, faces, UVs, weights and ring bookkeeping of one closed tube."""
    c = np.asarray(part.centres, dtype=np.float64)
    r = np.asarray(part.radii, dtype=np.float64)
    w = np.zeros((len(c), 24))
    for i, wd in enumerate(part.weights):
        for name, value in wd.items():
            w[i, _J[name]] = value
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(c, axis=0), axis=1))])
    t = np.linspace(0.0, s[-1], part.rings)
    centres = np.stack([np.interp(t, s, c[:, k]) for k in range(3)], axis=1)
    radii = np.stack([PchipInterpolator(s, r[:, k])(t) for k in range(2)], axis=1)
    weights = np.stack([np.interp(t, s, w[:, k]) for k in range(24)], axis=1)
    direction = np.gradient(centres, axis=0)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    a1 = np.asarray(part.seam_axis) - (direction @ np.asarray(part.seam_axis))[:, None] * direction
    a1 /= np.linalg.norm(a1, axis=1, keepdims=True)
    a2 = np.cross(direction, a1)
    m, n = part.rings, part.segments
    theta = 2 * np.pi * np.arange(n) / n
    ring = (centres[:, None] + radii[:, None, :1] * np.cos(theta)[None, :, None] * a1[:, None]
            + radii[:, None, 1:] * np.sin(theta)[None, :, None] * a2[:, None])
    poles = np.stack([centres[0] - direction[0] * radii[0].min() * 0.5,
                      centres[-1] + direction[-1] * radii[-1].min() * 0.5])
    verts = np.concatenate([ring.reshape(-1, 3), poles])
    vw = np.concatenate([np.repeat(weights, n, axis=0), weights[[0, -1]]])
    ring_centre = np.concatenate([np.repeat(centres, n, axis=0), centres[[0, -1]]])
    vid = lambda i, k: i * n + (k % n)  # noqa: E731
    # UV: column k in 0..n (the seam column n duplicates column 0), rows 1..m, poles per face.
    tid = lambda i, k: i * (n + 1) + k  # noqa: E731
    uv = [(k / n, (i + 1) / (m + 1)) for i in range(m) for k in range(n + 1)]
    pole_uv0 = len(uv)
    uv += [((k + 0.5) / n, 0.0) for k in range(n)] + [((k + 0.5) / n, 1.0) for k in range(n)]
    faces, uv_faces = [], []
    for i in range(m - 1):
        for k in range(n):
            faces += [(vid(i, k), vid(i, k + 1), vid(i + 1, k + 1)),
                      (vid(i, k), vid(i + 1, k + 1), vid(i + 1, k))]
            uv_faces += [(tid(i, k), tid(i, k + 1), tid(i + 1, k + 1)),
                         (tid(i, k), tid(i + 1, k + 1), tid(i + 1, k))]
    for k in range(n):
        faces += [(m * n, vid(0, k + 1), vid(0, k)), (m * n + 1, vid(m - 1, k), vid(m - 1, k + 1))]
        uv_faces += [(pole_uv0 + k, tid(0, k + 1), tid(0, k)),
                     (pole_uv0 + n + k, tid(m - 1, k), tid(m - 1, k + 1))]
    faces, uv_faces = np.asarray(faces), np.asarray(uv_faces)
    tri = verts[faces]
    volume = np.einsum("fi,fi->f", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6
    if volume < 0:  # make the winding counter-clockwise seen from outside
        faces, uv_faces = faces[:, ::-1], uv_faces[:, ::-1]
    return {"v": verts, "f": faces, "uv": np.asarray(uv), "uvf": uv_faces, "w": vw,
            "centre": ring_centre, "ring_centres": centres, "rings": m, "segments": n}


def _smooth_field(
    rng: np.random.Generator, points: np.ndarray, fields: int = 1, features: int = 4
) -> np.ndarray:
    """``fields`` random smooth scalar fields on ``points`` ``(N, fields)``, values ~ [-1, 1].

    Each is a sum of ``features`` random Fourier features (wavelengths around 1.5 m).
    """
    freq = rng.normal(0.0, 4.0, size=(3, fields * features))
    phase = rng.uniform(0, 2 * np.pi, size=fields * features)
    amp = rng.normal(size=(fields, features)) / np.sqrt(features)
    waves = np.sin(points @ freq + phase).reshape(len(points), fields, features)
    return np.einsum("nfk,fk->nf", waves, amp)


def _f32(x: np.ndarray) -> np.ndarray:
    """Round to float32-representable float64 values and flush |x| < 1e-9 to zero."""
    x = np.asarray(x, dtype=np.float32).astype(np.float64)
    x[np.abs(x) < 1e-9] = 0.0
    return x


@functools.lru_cache(maxsize=16)
def _build(gender: str, num_betas: int, seed: int) -> dict[str, object]:
    if gender not in _GENDERS:
        raise ValueError(f"gender: expected one of {list(_GENDERS)}, got {gender!r}")
    if num_betas < 1:
        raise ValueError(f"num_betas: expected >= 1, got {num_betas}")
    tubes = [_build_tube(p) for p in _parts(gender)]
    offsets = np.cumsum([0] + [len(t["v"]) for t in tubes])
    uv_offsets = np.cumsum([0] + [len(t["uv"]) for t in tubes])
    v = np.concatenate([t["v"] for t in tubes])
    faces = np.concatenate([t["f"] + o for t, o in zip(tubes, offsets)])
    uv_faces = np.concatenate([t["uvf"] + o for t, o in zip(tubes, uv_offsets)])
    # Atlas: 4 x 2 cells, one per part, with a margin.
    uvs = []
    for i, t in enumerate(tubes):
        col, row = i % 4, i // 4
        u0, v0 = col / 4 + 0.01, row / 2 + 0.01
        uvs.append(np.stack([u0 + t["uv"][:, 0] * 0.23, v0 + t["uv"][:, 1] * 0.48], axis=1))
    uv = np.concatenate(uvs)
    weights = np.concatenate([t["w"] for t in tubes])
    centre = np.concatenate([t["centre"] for t in tubes])
    # The nose: a bump on the front of the face, so renders show where the body faces.
    head = slice(offsets[1], offsets[2])
    hv = v[head]
    ny = 0.45 * _GENDERS[gender][0]
    bump = np.exp(-(hv[:, 0] / 0.018) ** 2 - ((hv[:, 1] - ny) / 0.025) ** 2) * (hv[:, 2] > 0)
    v[head, 2] += 0.025 * bump
    # The collars pull the top of the torso at the sides.
    torso = slice(offsets[0], offsets[1])
    tv = v[torso]
    top = np.clip((tv[:, 1] - 0.16) / 0.08, 0, 1) * np.clip((np.abs(tv[:, 0]) - 0.04) / 0.08, 0, 1)
    side = np.where(tv[:, 0] > 0, _J["left_collar"], _J["right_collar"])
    tw = weights[torso] * (1 - 0.6 * top[:, None])
    tw[np.arange(len(tv)), side] += 0.6 * top
    weights[torso] = tw
    weights = _f32(weights / weights.sum(1, keepdims=True))
    v = _f32(v)
    # Joint regressor: each joint is the mean of the ring nearest to its designed location.
    rows, cols = [], []
    designed = {
        "pelvis": (0, (0, -0.2)), "spine1": (0, (0, -0.09)), "spine2": (0, (0, 0.04)),
        "spine3": (0, (0, 0.1)), "neck": (1, (0, 0.31)), "head": (1, (0, 0.4)),
    }
    for side_name, arm, leg, foot in (("left", 2, 4, 6), ("right", 3, 5, 7)):
        sgn = 1 if side_name == "left" else -1
        for name, x in (("collar", 0.08), ("shoulder", 0.18), ("elbow", 0.44),
                        ("wrist", 0.70), ("hand", 0.80)):
            designed[f"{side_name}_{name}"] = (arm, (sgn * x, None))
        for name, yy in (("hip", -0.29), ("knee", -0.67), ("ankle", -1.05)):
            designed[f"{side_name}_{name}"] = (leg, (None, yy))
        designed[f"{side_name}_foot"] = (foot, ("z", 0.09))
    h, sw = _GENDERS[gender][:2]
    for name in SMPL_JOINT_NAMES:
        part, (a, b) = designed[name]
        t = tubes[part]
        rc = t["ring_centres"]
        if a == "z":  # along a foot
            key = np.abs(rc[:, 2] - b * h)
        elif b is None:  # along an arm (placed as in _parts)
            key = np.abs(np.abs(rc[:, 0]) - ((abs(a) - 0.18) * h + 0.18 * sw))
        else:  # along the torso, the head or a leg
            key = np.abs(rc[:, 1] - b * h)
        i = int(np.argmin(key))
        idx = offsets[part] + i * t["segments"] + np.arange(t["segments"])
        rows += [_J[name]] * len(idx)
        cols += list(idx)
    n = len(v)
    counts = np.bincount(rows, minlength=24)
    data = 1.0 / counts[np.asarray(rows)]
    j_regressor = sparse.csc_matrix((_f32(data), (rows, cols)), shape=(24, n))
    joints = j_regressor @ v
    # Shape blend shapes: height, girth, then random smooth radial fields.
    radial = v - centre
    radial /= np.maximum(np.linalg.norm(radial, axis=1, keepdims=True), 1e-6)
    base_seed = [seed, _GENDER_SEED[gender]]
    shapedirs = np.zeros((n, 3, num_betas))
    for k in range(num_betas):
        rng = np.random.default_rng(base_seed + [1000 + k])
        if k == 0:
            field = np.zeros((n, 3))
            field[:, 1] = 0.04 * (v[:, 1] - v[:, 1].min()) / np.ptp(v[:, 1])
            field[:, [0, 2]] = 0.01 * v[:, [0, 2]]
        elif k == 1:
            field = 0.015 * radial
        else:
            scale = 0.012 / np.sqrt(k - 1)
            scalar, vector = np.split(_smooth_field(rng, v, 4), [1], axis=1)
            field = scale * (scalar * radial + 0.2 * vector)
        shapedirs[:, :, k] = field
    # Pose blend shapes: smooth fields localised around the joint that rotates.
    posedirs = np.zeros((n, 3, 207))
    rng = np.random.default_rng(base_seed + [2000])
    for j in range(1, 24):
        local = np.exp(-((v - joints[j]) ** 2).sum(1) / (2 * 0.09**2))
        near = local > 1e-12  # elsewhere the field rounds to zero anyway
        fields = _smooth_field(rng, v[near], 36).reshape(-1, 9, 4)
        field = fields[:, :, :1] * radial[near, None] + 0.3 * fields[:, :, 1:]
        posedirs[near, :, 9 * (j - 1):9 * j] = (
            0.012 * local[near, None, None] * field
        ).transpose(0, 2, 1)
    kintree = np.stack([np.asarray(SMPL_PARENTS), np.arange(24)]).astype(np.int64)
    kintree[0, 0] = 4294967295
    return {
        "v_template": v,
        "shapedirs": _f32(shapedirs),
        "posedirs": _f32(posedirs),
        "J_regressor": j_regressor,
        "weights": weights,
        "f": faces.astype(np.uint32),
        "kintree_table": kintree,
        "J": joints,
        "uv": uv,
        "uv_faces": uv_faces.astype(np.int64),
    }


def synthetic_smpl_arrays(
    gender: str = "neutral", num_betas: int = 10, seed: int = 0
) -> dict[str, object]:
    """The synthetic model's arrays, named and shaped as in the official SMPL files.

    Args:
        gender: ``"neutral"``, ``"male"`` or ``"female"`` (slightly different bodies).
        num_betas: the number of shape components (the first ones do not depend on it).
        seed: the seed of the random blend shapes.

    Returns:
        ``v_template (N, 3)``, ``shapedirs (N, 3, num_betas)``, ``posedirs (N, 3, 207)``,
        ``J_regressor`` (scipy ``csc_matrix`` ``(24, N)``), ``weights (N, 24)``,
        ``f (F, 3) uint32``, ``kintree_table (2, 24) int64`` (root parent 4294967295) and
        ``J (24, 3)``; float arrays are float64 holding float32-representable values.
    """
    arrays = _build(gender, int(num_betas), int(seed))
    return {k: (v.copy() if hasattr(v, "copy") else v) for k, v in arrays.items()
            if k not in ("uv", "uv_faces")}


def synthetic_uv(gender: str = "neutral", seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The UV layout of the synthetic body: ``uv (T, 2)`` in ``[0, 1]`` and ``uv_faces (F, 3)``.

    ``uv_faces[f]`` indexes ``uv`` for the corners of face ``f`` (same order as ``f``).

    Args:
        gender: ``"neutral"``, ``"male"`` or ``"female"``.
        seed: the seed of the synthetic body (see :func:`synthetic_smpl_arrays`).

    Returns:
        ``(uv, uv_faces)``, new arrays.

    Raises:
        ValueError: on an unknown ``gender``.
    """
    arrays = _build(gender, 10, int(seed))
    return arrays["uv"].copy(), arrays["uv_faces"].copy()


def write_synthetic_model(
    folder: str | Path, gender: str = "neutral", num_betas: int = 10, seed: int = 0
) -> SyntheticModelPaths:
    """Write the synthetic body as ``.pkl`` (official layout), ``.npz`` and UV ``.obj``.

    Files: ``SYNTHETIC_SMPL_<GENDER>.pkl`` / ``.npz`` / ``.obj`` and
    ``SYNTHETIC_SMPL_<GENDER>_J_regressor_h36m.npy`` in ``folder`` (created when missing).
    The ``.obj`` lists the template vertices in model order, so its vertex ``i`` is
    the model's vertex ``i``.

    Args:
        folder: the folder to write into.
        gender: ``"neutral"``, ``"male"`` or ``"female"`` (lower case).
        num_betas: the number of shape components (``>= 1``).
        seed: the seed of the random blend shapes.

    Returns:
        The paths of the four files written.

    Raises:
        ValueError: on an unknown ``gender`` or ``num_betas`` below 1.

    Example:
        >>> import tempfile
        >>> from kornia_tpose.body.smpl import SMPL
        >>> with tempfile.TemporaryDirectory() as d:
        ...     paths = write_synthetic_model(d)
        ...     SMPL.from_file(paths.pkl).num_joints
        24
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    stem = f"SYNTHETIC_SMPL_{gender.upper()}"
    arrays = synthetic_smpl_arrays(gender, num_betas, seed)
    uv, uv_faces = synthetic_uv(gender, seed)
    paths = SyntheticModelPaths(folder / f"{stem}.pkl", folder / f"{stem}.npz",
                                folder / f"{stem}.obj", folder / f"{stem}_J_regressor_h36m.npy")
    # Each file is written under a temporary name and renamed into place, so that
    # processes writing the same cache concurrently never read a half-written file.
    regressor = h36m_regressor_from_smpl(arrays["J_regressor"].toarray())
    with atomic_write(paths.h36m_regressor) as handle:
        np.save(handle, regressor)
    with atomic_write(paths.pkl) as handle:
        handle.write(official_pkl_bytes(arrays))
    dense = dict(arrays)
    dense["J_regressor"] = arrays["J_regressor"].toarray()
    with atomic_write(paths.npz) as handle:
        np.savez(handle, **dense)
    lines = ["# kornia-tpose SYNTHETIC SMPL-layout body (made up; not the SMPL model)"]
    lines += [f"v {x:.8f} {y:.8f} {z:.8f}" for x, y, z in arrays["v_template"]]
    lines += [f"vt {u:.8f} {v:.8f}" for u, v in uv]
    lines += [
        f"f {a + 1}/{ta + 1} {b + 1}/{tb + 1} {c + 1}/{tc + 1}"
        for (a, b, c), (ta, tb, tc) in zip(arrays["f"].astype(np.int64), uv_faces)
    ]
    with atomic_write(paths.obj) as handle:
        handle.write(("\n".join(lines) + "\n").encode())
    return paths


def synthetic_smpl(
    num_betas: int = 10,
    *,
    gender: str = "neutral",
    seed: int = 0,
    vertex_joints: Mapping[str, int] | None = None,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> SMPL:
    """The synthetic body as an :class:`~kornia_tpose.body.smpl.SMPL` (arrays cached).

    Args:
        num_betas: the number of shape components.
        gender: ``"neutral"``, ``"male"`` or ``"female"``.
        seed: the seed of the random blend shapes.
        vertex_joints: vertex joints to append to the output joints (see
            :class:`~kornia_tpose.body.smpl.SMPL`; indices into this mesh's vertices).
        dtype: floating dtype of the buffers.
        device: where to put the buffers.

    Example:
        >>> smpl = synthetic_smpl()
        >>> smpl.num_joints, smpl.num_betas, smpl.joint_names[0]
        (24, 10, 'pelvis')
    """
    model = SMPL.from_arrays(_build(gender, int(num_betas), int(seed)),
                             vertex_joints=vertex_joints, dtype=dtype)
    return model if device is None else model.to(device)
