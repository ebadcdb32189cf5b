"""SPIN's preprocessed annotation files (``.npz``) as a TexturePose dataset.

SPIN (Kolotouros et al. 2019) and the code derived from it store each dataset split
as one ``.npz`` with, per image ``i``:

* ``imgname[i]``: the image path, relative to the dataset's image root (UTF-8 text);
  an image holding several people is listed once per person, each with its own box;
* ``center[i]`` ``(2,)`` and ``scale[i]``: the person's box, centred at ``center``
  (pixels, ``x`` right, ``y`` down) with side ``200 * scale`` pixels;
* ``part[i]`` ``(24, 3)``: 2D keypoints in pixels with a confidence (0: missing), in
  SPIN's 24-joint order (:data:`SPIN_J24_NAMES`);
* optional ``S[i]`` ``(24, 4)``: 3D joints (metres) with a confidence, same order;
  ``pose[i]`` ``(72,)`` SMPL axis-angle and ``shape[i]`` ``(10,)`` betas (SMPL
  fits, where the dataset has them), with SPIN's optional ``has_smpl[i]`` (1 where
  image ``i`` has a fit, 0 where its ``pose`` and ``shape`` are placeholder zeros,
  which then are no label); ``group[i]``: our addition, the clip or instant
  id for the consistency terms, integers or strings (clip names; see
  :func:`~kornia_tpose.training.data.dataset.group_id`), with the frames in file
  order. Without it the clips come from the image paths
  (:func:`~kornia_tpose.training.data.spin_groups.spin_groups`): Human3.6M's and
  MPI-INF-3DHP's as SPIN names them, every other image alone (COCO, MPII and LSP keep
  different people in one folder, 3DPW several people per sequence).

:class:`SpinNpzDataset` crops each box (an affine warp with OpenCV), resizes it to a
square of ``image_size`` and yields :class:`~kornia_tpose.training.data.dataset.PoseSample`
objects whose keypoints are in **SMPL's 24-joint order** (normalised crop
coordinates): SPIN's keypoints of joints that SMPL has (ankles, knees, hips,
wrists, elbows, shoulders, neck, pelvis; :data:`SPIN_J24_TO_SMPL`) are moved to their
SMPL joint, the others dropped, and SMPL joints no keypoint gives get confidence 0.
SPIN's hips and neck are annotation conventions close to, not equal to, SMPL's
joints. The 3D joints are mapped the same way, as ``(24, 4)`` with the confidence
last (0 for SMPL joints SPIN lacks), and kept only where the pelvis, the root every
loss and metric centres on, is given.

Pixel coordinates (``center``, ``part``) refer to the image as ``cv2.imread`` shows it
with its default flags, as SPIN reads it: with the file's EXIF orientation applied
(see :mod:`~kornia_tpose.training.data.image_files`). A confidence is a weight ``>= 0``,
not a probability: the losses weigh each keypoint or joint by it, and values above 1
are taken as given (SPIN's files hold 0 or 1).

The file comes from outside, so it is checked when the dataset is made, every message
naming the file, the field and the entry:

* the fields' shapes and values: finite numbers, confidences ``>= 0``, boxes of at
  least one pixel, group ids within int64, ``has_smpl`` 0 or 1;
* ``S`` in metres: an entry whose labelled joints (confidence ``> 0``) span more
  than 10 m along an axis is refused (millimetres? A body spans about 2 m);
* ``imgname`` a path relative to the image root (no absolute path, no ``..``), and
  no person box (``imgname``, ``center``, ``scale``) listed twice;
* every image's header: it exists, is in a format whose size is checked, 8 or 16
  bits (read, not decoded, so that a missing image is reported at once rather than
  when the sampler reaches it, hours into a run);
* each box overlapping its image, with a side ``200 * scale`` at most 10 times the
  image's longer side (SPIN's boxes are drawn around a person, at most a little
  larger than the image: a larger one is a ``scale`` given in pixels, the side
  rather than the side / 200);
* ``part`` in pixels: a file in which every labelled keypoint of every entry lies
  within ``[-1.5, 1.5]`` (the image's corner pixels) while the images are larger than
  16 pixels a side is refused (normalised coordinates, ``[-1, 1]`` or ``[0, 1]``?);
* keypoints finite in float32 once mapped into the crop, and the labelled ones that
  SMPL has within the bound of the keypoint losses
  (:data:`~kornia_tpose.losses.keypoints.NORMALIZED_KEYPOINT_BOUND` crop half-widths of
  the box's centre).
"""

from __future__ import annotations

import zipfile
import zlib
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import torch

from kornia_tpose.core.check import is_index
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat
from kornia_tpose.losses.keypoints import NORMALIZED_KEYPOINT_BOUND
from kornia_tpose.training.data.dataset import PoseSample
from kornia_tpose.training.data.image_files import check_image_file, decode_image, read_errors
from kornia_tpose.training.data.spin_groups import GroupRule, spin_groups
from kornia_tpose.training.data.units import (
    MAX_JOINT_SPAN,
    joint_spans,
    millimetres_message,
    normalised_message,
)

__all__ = ["SPIN_J24_NAMES", "SPIN_J24_TO_SMPL", "SpinNpzDataset", "read_spin_npz"]

#: SPIN's 24 ground-truth joints (``part`` and ``S``), in order.
SPIN_J24_NAMES = (
    "right_ankle", "right_knee", "right_hip", "left_hip", "left_knee", "left_ankle",
    "right_wrist", "right_elbow", "right_shoulder", "left_shoulder", "left_elbow",
    "left_wrist", "neck", "head_top", "pelvis", "thorax", "spine", "h36m_jaw",
    "h36m_head", "nose", "left_eye", "right_eye", "left_ear", "right_ear",
)

#: For each SPIN joint, the SMPL joint it stands for, or ``-1`` when SMPL has none.
SPIN_J24_TO_SMPL = (8, 5, 2, 1, 4, 7, 21, 19, 17, 16, 18, 20, 12, -1, 0,
                    -1, -1, -1, -1, -1, -1, -1, -1, -1)

_SMPL_JOINTS = 24
_PELVIS = SPIN_J24_NAMES.index("pelvis")
_MIN_SIDE = 1.0  # the smallest box side accepted, in pixels
# The largest box side accepted, as a multiple of its image's longer side. SPIN's boxes
# are drawn around one person (the person's extent times about 1.2), so that even a
# person filling the image gives a box a little larger than the image, and one cut by
# the border at most a few times it; 10 times the image is beyond any real box, and a
# scale given in pixels (the side, not the side / 200: 200 times too large) exceeds it
# for every person wider than a twentieth of the image.
_MAX_SIDE_PER_IMAGE = 10.0
_FLOAT32_MAX = float(np.finfo(np.float32).max)
_OPTIONAL = {"S": "the 3D joints", "pose": "the SMPL poses", "shape": "the SMPL betas",
             "group": "the group ids", "has_smpl": "which images have an SMPL fit"}


class _Members:
    """The arrays of an open ``.npz``, each read on demand with errors naming it."""

    def __init__(self, data, path: Path) -> None:
        self.data, self.path, self.files = data, path, list(data.files)

    def __contains__(self, name: str) -> bool:
        return name in self.files

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return np.asarray(self.data[name])
        except ValueError as err:
            if "allow_pickle" in str(err):  # an object array: loading it would unpickle
                raise ValueError(f"{self.path}: field {name!r}: expected an array of strings "
                                 "or numbers, got an array of Python objects, which is not "
                                 "loaded (that would unpickle code from the file); save it as "
                                 "np.array(values, dtype=str) or of numbers") from None
            raise ValueError(f"{self.path}: field {name!r}: cannot read it ({err})") from None
        except (zipfile.BadZipFile, zlib.error, OSError, EOFError) as err:
            raise ValueError(f"{self.path}: field {name!r}: cannot read it, the file is "
                             f"damaged or truncated ({err})") from None


def _field(data, name: str, path: Path, shape: Sequence[int | None], count: int | None,
           kind: str = "f") -> np.ndarray:
    value = np.asarray(data[name])
    if kind == "f" and value.dtype.kind not in "biuf":
        raise ValueError(f"{path}: field {name!r}: expected numbers, got dtype {value.dtype}")
    want = [count, *shape]
    if value.ndim != len(want) or any(w is not None and w != g
                                      for w, g in zip(want, value.shape, strict=True)):
        shown = tuple("N" if w is None else w for w in want)
        raise ValueError(f"{path}: field {name!r}: expected shape {shown} (N = {count} "
                         f"images), got {value.shape}")
    if kind == "f":
        value = value.astype(np.float64)
        if not np.isfinite(value).all():
            bad = np.unique(np.nonzero(~np.isfinite(value.reshape(len(value), -1)))[0])
            raise ValueError(f"{path}: field {name!r}: expected finite values, got NaN or "
                             f"infinite ones at images {bad[:5].tolist()}")
    return value


def _strings(values: np.ndarray, name: str, path: Path) -> np.ndarray:
    """A ``U`` or ``S`` array as ``str``; bytes are decoded as UTF-8, naming the entry."""
    if values.dtype.kind == "U":
        return values.astype(str)
    decoded = []
    for i, raw in enumerate(values.tolist()):
        try:
            decoded.append(raw.decode("utf-8"))
        except UnicodeDecodeError as err:
            raise ValueError(f"{path}: field {name!r}: entry {i}: expected UTF-8 text, got "
                             f"the bytes {raw!r} (byte 0x{raw[err.start]:02x} at offset "
                             f"{err.start}: {err.reason})") from None
    return np.array(decoded, dtype=str)


def _groups(data, path: Path, n: int) -> np.ndarray:
    """The ``group`` field: clip names (strings) or integer ids, kept exact in int64."""
    value = np.asarray(data["group"])
    if value.dtype.kind in "US":
        _field(data, "group", path, [], n, "s")  # the shape
        return _strings(value, "group", path)
    if value.dtype.kind in "iub":
        _field(data, "group", path, [], n, "s")  # the shape, without a cast to float
        if value.dtype.kind == "u" and value.size and value.max() >= 2**63:
            i = int(np.argmax(value >= 2**63))
            raise ValueError(f"{path}: field 'group': entry {i}: expected an integer within "
                             f"int64 (-2**63 to 2**63 - 1), got {int(value[i])}")
        return value.astype(np.int64)
    value = _field(data, "group", path, [], n)
    bad = (value != np.round(value)) | (np.abs(value) >= 2**63)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{path}: field 'group': entry {i}: expected an integer id within "
                         f"int64 (-2**63 to 2**63 - 1) or a clip name, got {float(value[i])!r}")
    return value.astype(np.int64)


def read_spin_npz(path: str | Path, required: Sequence[str] = ()) -> dict[str, np.ndarray]:
    """Read and check a SPIN annotation file; returns its fields as arrays.

    Args:
        path: the ``.npz`` file.
        required: optional fields (``"S"``, ``"pose"``, ``"shape"``, ``"group"``,
            ``"has_smpl"``) the caller needs: their absence is an error, not an empty
            label (validation needs ``"S"``, the 3D joints).

    Raises:
        FileNotFoundError: no such file, or a folder.
        ValueError: a file that is not an ``.npz`` (a zip archive of ``.npy`` arrays),
            truncated or damaged; a field that is missing, holds pickled objects or is
            malformed (a negative confidence, a box under one pixel, a group id beyond
            int64, an ``imgname`` that is not UTF-8, 3D joints ``S`` of an entry
            spanning more than 10 m: millimetres); no image. Each message names the
            file, the field and, for a value, the entry.
    """
    unknown = [k for k in required if k not in _OPTIONAL]
    if unknown:
        raise ValueError(f"required: expected fields among {list(_OPTIONAL)}, got {unknown}")
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"npz: expected a SPIN .npz file, got {path}, which does not "
                                "exist")
    if not path.is_file():
        raise FileNotFoundError(f"npz: expected a SPIN .npz file, got {path}, which is "
                                f"{'a folder' if path.is_dir() else 'not a file'}")
    try:
        archive = zipfile.is_zipfile(path)
        data = np.load(path, allow_pickle=False) if archive else None
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error) as err:
        raise ValueError(f"{path}: cannot read the .npz, the file is damaged or truncated "
                         f"({err})") from None
    if data is None or not isinstance(data, np.lib.npyio.NpzFile):
        raise ValueError(f"{path}: expected a SPIN .npz (a zip archive of .npy arrays, as "
                         "numpy.savez writes), got a file that is not a zip archive "
                         "(truncated, or another format)")
    with data as npz:
        data = _Members(npz, path)
        missing = [k for k in ("imgname", "center", "scale", "part") if k not in data]
        if missing:
            raise ValueError(f"{path}: missing fields {missing} (found {sorted(data.files)}); "
                             "expected SPIN's imgname, center, scale, part")
        absent = [k for k in required if k not in data]
        if absent:
            raise ValueError(f"{path}: missing the field {absent[0]!r} ({_OPTIONAL[absent[0]]}"
                             f"), which is required here (found {sorted(data.files)})")
        names = data["imgname"]
        if names.ndim != 1 or names.dtype.kind not in "US":
            raise ValueError(f"{path}: field 'imgname': expected N strings, got dtype "
                             f"{names.dtype} and shape {names.shape}")
        n = len(names)
        if n == 0:
            raise ValueError(f"{path}: field 'imgname': expected at least one image, got an "
                             "empty array (no image to train or validate on)")
        out = {"imgname": _strings(names, "imgname", path),
               "center": _field(data, "center", path, [2], n),
               "scale": _field(data, "scale", path, [], n),
               "part": _field(data, "part", path, [24, 3], n)}
        small = out["scale"] * 200 < _MIN_SIDE
        if small.any():
            i = int(np.flatnonzero(small)[0])
            raise ValueError(f"{path}: field 'scale': entry {i}: expected a positive box "
                             f"scale, with a side 200 * scale of at least {_MIN_SIDE:g} "
                             "pixel, got "
                             f"{float(out['scale'][i])!r} ({int(small.sum())} such entries)")
        for name, column in (("part", 2), ("S", 3)):
            if name not in data:
                continue
            if name == "S":
                out["S"] = _field(data, "S", path, [24, 4], n)
                _check_metres(out["S"], path)
            conf = out[name][..., column]
            negative = (conf < 0).any(1)
            if negative.any():
                i = int(np.flatnonzero(negative)[0])
                j = int(np.flatnonzero(conf[i] < 0)[0])
                raise ValueError(f"{path}: field {name!r}: entry {i}: joint {j} "
                                 f"({SPIN_J24_NAMES[j]}): expected a confidence >= 0 (0 for "
                                 f"a missing joint, a weight otherwise), got {float(conf[i, j])!r} "
                                 f"({int(negative.sum())} entries with negative ones)")
        for name, shape in (("pose", [72]), ("shape", [10]), ("has_smpl", [])):
            if name in data:
                out[name] = _field(data, name, path, shape, n)
        if "group" in data:
            out["group"] = _groups(data, path, n)
        if "has_smpl" in out and not np.isin(out["has_smpl"], (0.0, 1.0)).all():
            bad = np.unique(out["has_smpl"][~np.isin(out["has_smpl"], (0.0, 1.0))])
            raise ValueError(f"{path}: field 'has_smpl': expected 0 or 1 per image, got "
                             f"{bad[:5].tolist()}")
    if "S" in required and not (out["S"][:, _PELVIS, 3] > 0).any():
        raise ValueError(f"{path}: field 'S': expected 3D joints with the pelvis (SPIN joint "
                         f"{_PELVIS}, the root every 3D metric centres on) in some image, got "
                         "confidence 0 for it in every image")
    return out


def _check_metres(joints: np.ndarray, path: Path) -> None:
    """Refuse an entry of ``S`` whose labelled joints span more than a body can (mm?)."""
    span = joint_spans(joints[..., :3], joints[..., 3] > 0)  # -inf: no joint labelled
    wide = span > MAX_JOINT_SPAN
    if wide.any():
        i = int(np.flatnonzero(wide)[0])
        raise ValueError(f"{path}: field 'S': entry {i}: "
                         f"{millimetres_message(float(span[i]), 'labelled joints')} "
                         f"({int(wide.sum())} such entries)")


def _check_pixels(part: np.ndarray, smallest: np.ndarray, path: Path) -> None:
    """Refuse keypoints that are all in the corner pixels: normalised coordinates.

    Args:
        part: ``(N, 24, 3)`` keypoints (pixels) with their confidence.
        smallest: ``(N,)`` each entry's image's smaller side, in pixels.
        path: the file, for the message.
    """
    why = normalised_message(part, smallest)
    if why is not None:
        raise ValueError(f"{path}: field 'part': expected keypoints in pixels of the image "
                         f"(SPIN's layout), {why}")


def _to_smpl(values: np.ndarray) -> np.ndarray:
    """``(..., 24, C)`` SPIN joints to SMPL's order; rows SMPL lacks stay zero."""
    out = np.zeros((*values.shape[:-2], _SMPL_JOINTS, values.shape[-1]), values.dtype)
    for spin, smpl in enumerate(SPIN_J24_TO_SMPL):
        if smpl >= 0:
            out[..., smpl, :] = values[..., spin, :]
    return out


class SpinNpzDataset(torch.utils.data.Dataset):
    """The images of a SPIN ``.npz`` as crops (see the module).

    Each item is a :class:`~kornia_tpose.training.data.dataset.PoseSample`.

    Args:
        npz: the annotation file.
        image_root: the folder ``imgname`` is relative to.
        image_size: side of the square crops.
        labels: ``"keypoints"`` (2D keypoints only) or ``"3d"`` (also the 3D joints,
            pose and betas where the file has them; with ``has_smpl``, the pose and
            betas only of the images whose ``has_smpl`` is 1).
        required: optional fields that must be in the file, see :func:`read_spin_npz`
            (``("S",)`` for validation, which scores the 3D joints).
        groups: the file's ``group`` field where it has one, else the clips
            :func:`~kornia_tpose.training.data.spin_groups.spin_groups` finds
            (``"auto"``); ``"folder"``, ``"image"`` or a function of the image name
            returning ``(group, frame)`` are used in place of the field. The clips it
            finds are named after the file as given (``"{npz}:{clip}"``), so that the
            datasets of several files (a ``torch.utils.data.ConcatDataset``) never
            share a group; the ids of a ``group`` field or of a function are kept as
            they are (make them distinct across files yourself).

    Raises:
        FileNotFoundError: when the file, ``image_root`` or an image is missing.
        OSError: when an image cannot be read.
        ValueError: see :func:`read_spin_npz`; also for an ``imgname`` that is absolute
            or holds ``..``, a person box listed twice, an image whose header is refused
            (:func:`~kornia_tpose.training.data.image_files.check_image_file`), a box
            wholly outside its image or with a side more than 10 times the image's
            longer side (a ``scale`` in pixels), keypoints that are all within
            ``[-1.5, 1.5]`` in images larger than 16 pixels (normalised coordinates),
            keypoints beyond float32 in the crop, or labelled keypoints far from their
            box; see :func:`~kornia_tpose.training.data.spin_groups.spin_groups` for
            ``groups``.
        TypeError: see :func:`~kornia_tpose.training.data.spin_groups.spin_groups`.

    Attributes:
        groups: the group id of every image (what
            :class:`~kornia_tpose.training.data.sampler.GroupBatchSampler` needs).
        frames: the order of every image within its group.
        group_rule: what the groups are, in words.
    """

    def __init__(self, npz: str | Path, image_root: str | Path, image_size: int = 224,
                 labels: str = "keypoints", required: Sequence[str] = (),
                 groups: GroupRule = "auto") -> None:
        if labels not in ("keypoints", "3d"):
            raise ValueError(f"labels: expected 'keypoints' or '3d', got {labels!r}")
        if not is_index(image_size) or image_size < 8:
            raise ValueError("image_size: expected an int >= 8 (the side of the square "
                             f"crops), got {image_size!r}")
        self.path = Path(npz)
        self.root = Path(image_root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"image_root: {self.root} is not a folder")
        self.data = read_spin_npz(self.path, required)
        self.image_size = int(image_size)
        self.labels = labels
        names = self.data["imgname"]
        for index, name in enumerate(names):  # the names come from outside
            relative = Path(name)
            if relative.is_absolute() or relative.drive or name.startswith(("/", "\\")):
                raise ValueError(f"{self.path}: field 'imgname': entry {index}: expected a path "
                                 f"relative to image_root, got the absolute path {str(name)!r}")
            if ".." in relative.parts:
                raise ValueError(f"{self.path}: field 'imgname': entry {index}: expected a path "
                                 f"inside image_root without '..', got {str(name)!r}")
        self._check_entries()
        if "group" in self.data and isinstance(groups, str) and groups == "auto":
            self.groups = [str(g) if isinstance(g, str) else int(g)
                           for g in self.data["group"].tolist()]
            seen: dict[int | str, int] = {}
            self.frames = []
            for g in self.groups:
                self.frames.append(seen.get(g, 0))
                seen[g] = self.frames[-1] + 1
            self.group_rule = "the file's 'group' field"
        else:
            found = spin_groups(names, groups, namespace=str(self.path),
                                source=f"{self.path}: ")
            self.groups, self.frames, self.group_rule = found.groups, found.frames, found.rule

    def _check_entries(self) -> None:
        """Refuse, before any image is decoded, what would fail or mislead later.

        Every image's header is read (format and size; nothing is decoded), so that a
        missing or unreadable image is reported now, not when the sampler reaches it.
        """
        data, size = self.data, self.image_size
        first: dict[tuple, int] = {}
        for i, name in enumerate(data["imgname"]):
            box = (Path(name).as_posix(), *data["center"][i].tolist(), float(data["scale"][i]))
            j = first.setdefault(box, i)
            if j != i:  # one image may hold several people, each with its own box
                raise ValueError(f"{self.path}: field 'imgname': entries {j} and {i}: "
                                 "expected each person box once, got the image "
                                 f"{str(name)!r} with the same center "
                                 f"{data['center'][i].tolist()} and scale "
                                 f"{float(data['scale'][i])!r} twice")
        side = 200.0 * data["scale"]
        half = side / 2
        smallest = []  # each image's smaller side, either way round
        for i, name in enumerate(data["imgname"]):
            file = self.root / name
            header = check_image_file(file, f"{self.path}: field 'imgname': entry {i}: "
                                            f"cannot read {file}")
            smallest.append(min(header.width, header.height))
            longer = max(header.width, header.height)
            if side[i] > _MAX_SIDE_PER_IMAGE * longer:
                scale = float(data["scale"][i])
                raise ValueError(f"{self.path}: field 'scale': entry {i}: expected a box of "
                                 f"side 200 * scale at most {_MAX_SIDE_PER_IMAGE:g} times the "
                                 f"image's longer side ({str(name)!r}, {header.width} x "
                                 f"{header.height} pixels), got scale {scale!r}, a side of "
                                 f"{float(side[i]):g} pixels: scale is the box side / 200, not "
                                 f"the side in pixels (a side of {scale:g} pixels is scale "
                                 f"{scale / 200:g})")
            cx, cy = (float(c) for c in data["center"][i])
            # The decoded image may be the stored one turned a quarter (EXIF orientation):
            # a box is refused only when it misses both.
            misses = [cx + half[i] <= 0 or cx - half[i] >= w or cy + half[i] <= 0
                      or cy - half[i] >= h
                      for w, h in ((header.width, header.height),
                                   (header.height, header.width))]
            if all(misses):
                raise ValueError(f"{self.path}: field 'center': entry {i}: expected a box "
                                 f"that overlaps the image {str(name)!r} ({header.width} x "
                                 f"{header.height} pixels, either way round), got center "
                                 f"[{cx!r}, {cy!r}] with side {float(side[i])!r} (200 * "
                                 "scale), wholly outside it: the crop would be black")
        # The keypoints as __getitem__ maps them, finite within float32 (the tensors').
        k = size / side
        pixels = (data["part"][..., :2] - data["center"][:, None, :]) * k[:, None, None]
        normalised = (2 * (pixels + (size - 1) / 2) + 1) / size - 1
        bad = ~(np.isfinite(normalised) & (np.abs(normalised) <= _FLOAT32_MAX)).all((1, 2))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"{self.path}: field 'part': entry {i}: expected keypoints whose "
                             "crop coordinates are finite in float32, got "
                             f"{float(np.abs(data['part'][i, :, :2]).max())!r} at most "
                             f"with a box of side {float(side[i])!r}")
        _check_pixels(data["part"], np.array(smallest), self.path)
        # the labelled keypoints kept (SMPL's joints) within the bound PoseSample's
        # value check asks for; refused here whatever the value checks, as a data error
        kept = np.array(SPIN_J24_TO_SMPL) >= 0
        far = (np.abs(normalised) > NORMALIZED_KEYPOINT_BOUND).any(-1)
        far &= (data["part"][..., 2] > 0) & kept
        if far.any():
            i, j = (int(v) for v in np.argwhere(far)[0])
            distance = float(np.abs(normalised[i, j]).max())
            raise ValueError(
                f"{self.path}: field 'part': entry {i}: expected labelled keypoints within "
                f"{NORMALIZED_KEYPOINT_BOUND:g} crop half-widths of the box's centre, got "
                f"{SPIN_J24_NAMES[j]} at pixel {data['part'][i, j, :2].tolist()}, "
                f"{distance:.3g} half-widths from the centre {data['center'][i].tolist()} "
                f"(box side {float(side[i])!r}): the box of another person, or keypoints of "
                "another image")

    def __len__(self) -> int:
        return len(self.data["imgname"])

    def _crop(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """The affine map ``(2, 3)`` from image pixels to crop pixels, and the crop."""
        name = self.data["imgname"][index]
        file = self.root / name
        source = f"{self.path}: image {index}: cannot read {file}"
        with read_errors(source):
            raw = file.read_bytes()
        image = decode_image(raw, source)  # the header's size checked first
        size = self.image_size
        side = 200.0 * float(self.data["scale"][index])
        cx, cy = self.data["center"][index]
        k = size / side
        # OpenCV pixel centres: the box's centre maps to the crop's centre
        affine = np.array([[k, 0.0, (size - 1) / 2 - k * cx],
                           [0.0, k, (size - 1) / 2 - k * cy]])
        crop = cv2.warpAffine(image, affine, (size, size), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_CONSTANT)
        return affine, crop

    def __getitem__(self, index: int) -> PoseSample:
        affine, crop = self._crop(index)
        size = self.image_size
        image = torch.from_numpy(crop[..., ::-1].copy()).permute(2, 0, 1).float() / 255
        part = self.data["part"][index]
        pixels = part[:, :2] @ affine[:, :2].T + affine[:, 2]
        normalised = (2 * pixels + 1) / size - 1  # OpenCV pixels, align_corners=False
        keypoints = _to_smpl(np.concatenate([normalised, part[:, 2:]], 1))
        sample = {"keypoints": torch.from_numpy(keypoints[:, :2]).float(),
                  "keypoint_confidence": torch.from_numpy(keypoints[:, 2]).float()}
        if self.labels == "3d":
            if "S" in self.data:
                joints = _to_smpl(self.data["S"][index])  # (24, 4), confidence last
                if joints[0, 3] > 0:  # the losses and metrics centre on the pelvis
                    sample["joints3d"] = torch.from_numpy(joints).float()
            fitted = "has_smpl" not in self.data or self.data["has_smpl"][index] > 0
            if "pose" in self.data and "shape" in self.data and fitted:
                pose = torch.from_numpy(self.data["pose"][index]).float().reshape(24, 3)
                sample["pose"] = axis_angle_to_rotmat(pose)
                sample["betas"] = torch.from_numpy(self.data["shape"][index]).float()
        return PoseSample(image, group=self.groups[index], frame=self.frames[index], **sample)
