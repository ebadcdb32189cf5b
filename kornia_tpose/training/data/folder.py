"""A data folder layout for ``kornia-tpose fit`` and ``kornia-tpose demo --data``.

Layout::

    my_data/
      annotations.json
      images/...            (PNG, JPEG, BMP, WebP, TIFF or Netpbm files, 8 or 16 bits)

``annotations.json`` is a list with one entry per image::

    {"image": "images/clip0_000.png",     # path relative to the folder
     "group": 0,                          # clip (or instant): an id or a name
     "frame": 0,                          # order inside the group
     "keypoints": [[u, v, c], ...],       # pixels, one per body joint (24, SMPL order),
                                          # c = confidence (a weight >= 0), 0 for a
                                          # missing keypoint
     "joints3d": [[x, y, z], ...],        # optional: metres, camera frame (evaluation)
     "view": 0,                           # optional: the camera of a multi-view instant
     "extrinsics": [[r, r, r, t], ...]}   # optional, with "view": 4 x 4 camera-from-world

**Clips and instants.** A group is a clip (its frames ordered by ``frame``) unless its
entries give ``view``: then it is one instant seen by several cameras, each entry one
view. ``kornia-tpose train`` cuts clips into windows of ``--frames-per-group`` frames
but keeps every instant whole, whatever its number of views. ``extrinsics`` is the
view's calibration, the rigid camera-from-world transform ``[[R, t], [0, 0, 0, 1]]``
(``x_camera = R x_world + t``, as :class:`kornia.geometry.camera.PinholeCamera`'s
extrinsics): with it the mesh consistency term compares the views' posed meshes
turned into the first view's frame (paper §3.4, Eq. 6), without it their canonical
meshes.

Images should be square crops around the person. They are resized to the size asked
for, keypoints rescaled with them; a non-square image is first padded with black,
centred, to a square (its longer side), its keypoints moved with it: never stretched.
The keypoints (and a camera fitted to them) then refer to the padded square. Pixel
coordinates refer to the image as ``cv2.imread`` shows it, with the file's EXIF
orientation applied (see :mod:`~kornia_tpose.training.data.image_files`).

The folder is input from outside, so :func:`load_folder` checks all of it before
returning anything, and every message names the file, the entry index and the field:

* the file is UTF-8 JSON (a byte order mark is accepted): a non-empty list of objects;
* ``image`` is a path inside the folder (no absolute paths, no ``..`` or symbolic
  link leading out of it, checked on the resolved paths) to an image OpenCV decodes,
  in a format whose header gives its size (PNG, JPEG, BMP, WebP, TIFF, Netpbm; 8 or 16
  bits per sample, floating-point images such as PFM are refused), that
  size checked, for every entry, before any image is decoded
  (:mod:`kornia_tpose.training.data.image_files`: a crafted header declaring 100000 x 100000
  pixels is refused, naming the file);
* ``group`` is an integer or a clip name (a string, as
  :class:`~kornia_tpose.training.data.dataset.PoseSample` takes it, batched under
  :func:`~kornia_tpose.training.data.dataset.group_id`), ``frame`` (optional, 0 when
  left out) an integer (``2.0`` is taken, ``0.7`` and ``true`` are refused), both
  within int64;
* ``keypoints`` is a list of ``[u, v, c]`` rows of numbers, the same count in every
  entry (the body's joint count when ``num_joints`` is given); ``u, v`` are finite,
  ``c`` is finite and ``>= 0``; an entry whose confidences are all 0 gives a warning.
  A confidence is a weight, not a probability: the keypoint losses weigh each
  keypoint by it, so one of 2 counts twice as much as one of 1, and values above 1
  are taken as given (SPIN's files hold 0 or 1, OpenPose's detections lie in
  ``[0, 1]``);
* ``u, v`` are pixels: a folder in which every labelled keypoint (``c > 0``) of every
  entry lies within ``[-1.5, 1.5]`` (the image's corner pixels) while the images are
  larger than 16 pixels a side is refused (normalised coordinates, ``[-1, 1]`` or
  ``[0, 1]``?), and so is a labelled keypoint more than 1.5 image sizes outside its
  image (:data:`~kornia_tpose.losses.keypoints.NORMALIZED_KEYPOINT_BOUND` in normalised
  coordinates);
* ``joints3d`` (optional) is a list of ``[x, y, z]`` rows of finite numbers, one per
  keypoint, given for every entry or for none, in metres: an entry whose joints span
  more than 10 m along an axis is refused (millimetres? A body spans about 2 m);
* no field is ``null`` (leave an optional field out instead), and there is no other
  field (a misspelled ``"jonts3d"`` would otherwise drop the evaluation silently);
* ``view`` (optional) is an integer ``>= 0``, given for every entry of a group or for
  none of them; the views of an instant are one moment, so they share one ``frame``
  (left out: 0), and each view is given once;
* ``extrinsics`` (optional) is a list of 4 rows of 4 finite numbers, given for every
  entry or for none, and only with ``view``: a rigid transform, whose rotation is
  orthonormal with determinant +1 (within ``1e-2``: calibration files round their
  rotations) and whose last row is ``[0, 0, 0, 1]`` (a scaled, reflected or projective
  matrix is refused);
* no two entries share a ``(group, frame)`` pair (``(group, view)`` for an instant) or
  an image file (compared once the paths are resolved).

:func:`write_folder` writes this layout into a new or empty folder only: it refuses a
folder that holds anything (an existing data set is never replaced nor merged
into), and writes ``annotations.json`` last, through a temporary file renamed into
place, so that an interrupted write leaves no annotations that list missing images.
"""

from __future__ import annotations

import difflib
import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from kornia_tpose.core.check import check_positive
from kornia_tpose.core.files import atomic_write
from kornia_tpose.geometry.camera import normalized_to_pixels, pixels_to_normalized
from kornia_tpose.losses.keypoints import NORMALIZED_KEYPOINT_BOUND
from kornia_tpose.training.data.dataset import group_id
from kornia_tpose.training.data.image_files import check_image_file, decode_image
from kornia_tpose.training.data.units import (
    MAX_JOINT_SPAN,
    joint_spans,
    millimetres_message,
    normalised_message,
)

__all__ = ["FolderData", "load_folder", "write_folder"]

_INT64 = 2**63
_FIELDS = ("image", "group", "frame", "keypoints", "joints3d", "view", "extrinsics")
# How far a view's rotation may be from orthonormal: calibration files round their
# rotations (to 4 decimals, R R^T is up to ~3e-4 from the identity; to 3, ~3e-3), while a
# scaled matrix (1.1 R: 0.21) or a reflection (determinant -1) is far outside it.
_ROTATION_TOLERANCE = 1e-2
_FLOAT32_MAX = float(np.finfo(np.float32).max)


@dataclass
class FolderData:
    """The contents of a data folder, as tensors.

    Attributes:
        images: ``(B, 3, S, S)`` RGB in ``[0, 1]``.
        keypoints: ``(B, K, 2)`` normalised image coordinates.
        confidence: ``(B, K)``.
        group: ``(B,)`` int64 ids (:func:`~kornia_tpose.training.data.dataset.group_id` of
            the entries' groups: an integer stays itself, a clip name is hashed).
        frame: ``(B,)`` int64.
        joints3d: ``(B, K3, 3)`` or ``None`` when no entry has it.
        names: the image paths, as listed.
        view: ``(B,)`` int64, the camera of each view of an instant and ``-1`` for the
            frames of a clip; ``None`` when no entry has a view.
        extrinsics: ``(B, 4, 4)`` camera-from-world transforms, or ``None`` when no
            entry has them.
    """

    images: torch.Tensor
    keypoints: torch.Tensor
    confidence: torch.Tensor
    group: torch.Tensor
    frame: torch.Tensor
    joints3d: torch.Tensor | None
    names: list[str]
    view: torch.Tensor | None = None
    extrinsics: torch.Tensor | None = None

    def instants(self) -> list[int]:
        """The group ids whose entries are the views of one instant (sorted)."""
        if self.view is None:
            return []
        return sorted({int(g) for g in self.group[self.view >= 0]})

    def multiview(self) -> bool:
        """Whether every group is a multi-view instant (and none a clip)."""
        return self.view is not None and bool((self.view >= 0).all())


def _describe(value: object) -> str:
    """A short description of a JSON value, for messages."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        text = repr(value)
        return text if len(text) <= 40 else text[:37] + "..."
    if isinstance(value, str):
        text = repr(value)
        return f"the string {text if len(text) <= 40 else text[:37] + '...'}"
    if isinstance(value, list):
        return f"a list of {len(value)} item{'s' if len(value) != 1 else ''}"
    if isinstance(value, dict):
        return "an object"
    return type(value).__name__


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _as_float(value: int | float) -> float:
    try:
        return float(value)
    except OverflowError:  # an int beyond the float range
        return math.inf if value > 0 else -math.inf


def _finite32(values: np.ndarray) -> np.ndarray:
    """Where ``values`` are finite and within the float32 range (the tensors' dtype)."""
    return np.isfinite(values) & (np.abs(values) <= _FLOAT32_MAX)


def _integer(value: object, where: str, expected: str = "an integer") -> int:
    """``value`` as an int: ints and integral floats; refuses bools, fractions, strings."""
    if _is_number(value):
        number = _as_float(value) if isinstance(value, float) else value
        if isinstance(number, int) or (math.isfinite(number) and number.is_integer()):
            number = int(number)
            if -_INT64 <= number < _INT64:
                return number
            expected = expected.replace("an integer", "an integer within int64 (-2**63 to "
                                        "2**63 - 1)", 1)
    raise ValueError(f"{where}: expected {expected}, got {_describe(value)}")


def _rows(value: object, where: str, form: str, names: str, expected: int | None,
          expected_why: str) -> np.ndarray:
    """A list of rows of ``len(names)`` numbers as a ``(N, width)`` float64 array."""
    width = len(names.split(", "))
    if not isinstance(value, list):
        raise ValueError(f"{where}: expected a list of {form}, got {_describe(value)}")
    if not value:
        raise ValueError(f"{where}: expected a list of {form} with at least one row, got an "
                         "empty list")
    out = np.empty((len(value), width), dtype=np.float64)
    for j, row in enumerate(value):
        if not isinstance(row, list) or len(row) != width:
            got = (f"a row of {len(row)} number{'s' if len(row) != 1 else ''}"
                   if isinstance(row, list) else _describe(row))
            raise ValueError(f"{where}: row {j}: expected [{names}] ({width} numbers, "
                             f"a row of {form}), got {got}")
        for k, item in enumerate(row):
            if not _is_number(item):
                raise ValueError(f"{where}: row {j}: expected [{names}] as numbers, got "
                                 f"{_describe(item)} for {names.split(', ')[k]}")
            out[j, k] = _as_float(item)
    if expected is not None and len(value) != expected:
        raise ValueError(f"{where}: expected {expected} rows of {form} ({expected_why}), got "
                         f"{len(value)} row{'s' if len(value) != 1 else ''}")
    return out


def _read_entries(index: Path) -> list:
    raw = index.read_bytes()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        raise ValueError(f"{index}: expected UTF-8 text, got the byte "
                         f"0x{raw[error.start]:02x} at offset {error.start} "
                         f"({error.reason})") from None
    try:
        entries = json.loads(text)
    except json.JSONDecodeError as error:
        raise ValueError(f"{index}: invalid JSON at line {error.lineno}, column "
                         f"{error.colno}: {error.msg}") from None
    except RecursionError:
        raise ValueError(f"{index}: invalid annotations: JSON nested too deeply") from None
    if not isinstance(entries, list) or not entries:
        got = "an empty list" if entries == [] else _describe(entries)
        raise ValueError(f"{index}: expected a non-empty JSON list of entries (objects), "
                         f"got {got}")
    return entries


@dataclass
class _Entry:
    image: str
    group: int | str
    frame: int
    keypoints: np.ndarray
    joints3d: np.ndarray | None
    view: int | None
    extrinsics: np.ndarray | None


def _rigid(value: object, where: str) -> np.ndarray:
    """``value`` as a ``(4, 4)`` rigid camera-from-world transform, or an error."""
    rows = _rows(value, where, "a 4 x 4 transform [[r, r, r, t], ..., [0, 0, 0, 1]]",
                 "a, b, c, d", 4, "a 4 x 4 camera-from-world transform")
    bad = ~_finite32(rows).all(1)
    if bad.any():
        j = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{where}: row {j}: expected finite numbers (within float32), got "
                         f"{rows[j].tolist()}")
    if np.abs(rows[3] - (0, 0, 0, 1)).max() > 1e-6:
        raise ValueError(f"{where}: row 3: expected [0, 0, 0, 1] (a rigid camera-from-world "
                         f"transform), got {rows[3].tolist()}")
    rotation = rows[:3, :3]
    error = float(np.abs(rotation @ rotation.T - np.eye(3)).max())
    determinant = float(np.linalg.det(rotation))
    if error > _ROTATION_TOLERANCE or determinant < 0:
        what = (f"R R^T differs from the identity by {error:.3g}" if error > _ROTATION_TOLERANCE
                else f"its determinant is {determinant:.3g}, a reflection")
        raise ValueError(f"{where}: expected a rotation R in the first 3 rows and columns "
                         f"(orthonormal, determinant +1, within {_ROTATION_TOLERANCE:g}), got "
                         f"one where {what}")
    return rows


def _check_entry(entry: object, where: str, num_joints: int | None,
                 counts: dict[str, tuple[int, int]], i: int) -> _Entry:
    if not isinstance(entry, dict):
        raise ValueError(f"{where}: expected an object {{\"image\": ..., \"group\": ..., "
                         f"\"keypoints\": ...}}, got {_describe(entry)}")
    unknown = [k for k in entry if k not in _FIELDS]
    if unknown:
        close = difflib.get_close_matches(str(unknown[0]), _FIELDS, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(f"{where}: unknown field {unknown[0]!r}{hint}; the fields are "
                         f"{', '.join(repr(k) for k in _FIELDS)}")
    missing = [k for k in ("image", "group", "keypoints") if k not in entry]
    if missing:
        raise ValueError(f"{where}: lacks the field{'s' if len(missing) > 1 else ''} "
                         f"{', '.join(repr(k) for k in missing)} (needs 'image', 'group' "
                         "and 'keypoints')")
    nulls = [k for k in _FIELDS if k in entry and entry[k] is None]
    if nulls:
        raise ValueError(f"{where}: field {nulls[0]!r}: expected a value, got null (leave "
                         "an optional field out instead)")
    image = entry["image"]
    if not isinstance(image, str) or not image.strip():
        raise ValueError(f"{where}: field 'image': expected a path relative to the folder, "
                         f"got {_describe(image)}")
    group = entry["group"]
    if not isinstance(group, str):
        group = _integer(group, f"{where}: field 'group'", "an integer or a clip name")
    elif not group.strip():
        raise ValueError(f"{where}: field 'group': expected an integer or a clip name, got "
                         "an empty string")
    frame = _integer(entry.get("frame", 0), f"{where}: field 'frame'")
    if num_joints is not None:
        expected, why = num_joints, f"one per joint of the body, which has {num_joints}"
    elif "keypoints" in counts:
        expected, why = counts["keypoints"][0], f"as many as entry {counts['keypoints'][1]}"
    else:
        expected, why = None, ""
    kp = _rows(entry["keypoints"], f"{where}: field 'keypoints'", "keypoints "
               "[[u, v, c], ...]", "u, v, c", expected, why)
    counts.setdefault("keypoints", (len(kp), i))
    bad = ~_finite32(kp[:, :2]).all(1)
    if bad.any():
        j = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{where}: field 'keypoints': row {j}: expected finite u, v (pixels, "
                         "within float32; a missing keypoint has finite u, v and c = 0), got "
                         f"[{float(kp[j, 0])!r}, {float(kp[j, 1])!r}]")
    conf = kp[:, 2]
    bad = ~(_finite32(conf) & (conf >= 0))
    if bad.any():
        j = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{where}: field 'keypoints': row {j}: expected a confidence c that "
                         f"is finite and >= 0 (0 for a missing keypoint), got "
                         f"{float(conf[j])!r}")
    joints3d = None
    if "joints3d" in entry:
        joints3d = _rows(entry["joints3d"], f"{where}: field 'joints3d'", "3D joints "
                         "[[x, y, z], ...]", "x, y, z", len(kp),
                         "one per keypoint of the entry")
        bad = ~_finite32(joints3d).all(1)
        if bad.any():
            j = int(np.flatnonzero(bad)[0])
            raise ValueError(f"{where}: field 'joints3d': row {j}: expected finite x, y, z "
                             f"(metres, within float32), got {joints3d[j].tolist()}")
        span = float(joint_spans(joints3d[None])[0])
        if span > MAX_JOINT_SPAN:
            raise ValueError(f"{where}: field 'joints3d': {millimetres_message(span)}")
    view = None
    if "view" in entry:
        view = _integer(entry["view"], f"{where}: field 'view'", "an integer >= 0")
        if view < 0:
            raise ValueError(f"{where}: field 'view': expected an integer >= 0, got {view}")
    extrinsics = None
    if "extrinsics" in entry:
        if view is None:
            raise ValueError(f"{where}: field 'extrinsics': expected only with 'view' (the "
                             "calibration of a view of a multi-view instant), got it "
                             "without")
        extrinsics = _rigid(entry["extrinsics"], f"{where}: field 'extrinsics'")
    return _Entry(image, group, frame, kp, joints3d, view, extrinsics)


def _image_file(root: Path, resolved_root: Path, name: str, where: str) -> Path:
    """The file of an entry's image, refused unless it lies inside the folder."""
    relative = Path(name)
    if relative.is_absolute() or relative.drive or name.startswith(("/", "\\")):
        raise ValueError(f"{where}: field 'image': expected a path relative to the folder "
                         f"{root}, got the absolute path {name!r}")
    file = root / relative
    resolved = file.resolve()
    if not resolved.is_relative_to(resolved_root):
        raise ValueError(f"{where}: field 'image': expected a path inside the folder "
                         f"{resolved_root}, got {name!r}, which leads to {resolved}")
    if not resolved.exists():
        raise FileNotFoundError(f"{where}: field 'image': cannot read the image {name!r}: "
                                f"no such file ({file})")
    if not resolved.is_file():
        raise ValueError(f"{where}: field 'image': cannot read the image {name!r}: "
                         f"{file} is not a file")
    return resolved


def _image_source(where: str, name: str) -> str:
    return f"{where}: field 'image': cannot read the image {name!r}"


def _decode(file: Path, name: str, where: str) -> np.ndarray:
    source = _image_source(where, name)
    try:
        raw = file.read_bytes()
    except OSError as error:
        raise OSError(f"{source}: {error.strerror or error}") from None
    return decode_image(raw, source)


def _check_all_or_none(entries: list[_Entry], field: str, index: Path) -> None:
    """``field`` in every entry or in none."""
    lacking = [i for i, e in enumerate(entries) if getattr(e, field) is None]
    if 0 < len(lacking) < len(entries):
        shown = ", ".join(map(str, lacking[:10])) + (", ..." if len(lacking) > 10 else "")
        raise ValueError(f"{index}: field {field!r}: expected in every entry or in none, got "
                         f"{len(entries) - len(lacking)} entries with it and {len(lacking)} "
                         f"without (entries {shown})")


def _check_pairs(entries: list[_Entry], index: Path | str, items: str = "entries") -> None:
    """Each frame of a clip once; an instant's entries all views, one frame, each view once."""
    members: dict[int | str, list[int]] = {}
    for i, e in enumerate(entries):
        members.setdefault(e.group, []).append(i)
    for group, idx in members.items():
        views = [i for i in idx if entries[i].view is not None]
        if views and len(views) < len(idx):
            other = next(i for i in idx if entries[i].view is None)
            raise ValueError(f"{index}: {items} {views[0]} and {other}: field 'view': "
                             f"expected for every entry of group {group!r} or for none (an "
                             f"instant's views or a clip's frames), got it in {len(views)} of "
                             f"its {len(idx)} entries")
        field, key = ("view", "view") if views else ("frame", "frame")
        first: dict[int, int] = {}
        for i in idx:
            e = entries[i]
            if views and e.frame != entries[idx[0]].frame:
                raise ValueError(f"{index}: {items} {idx[0]} and {i}: field 'frame': expected "
                                 f"one frame for the views of instant {group!r} (one moment; "
                                 f"a clip seen by several cameras is one group per instant), "
                                 f"got {entries[idx[0]].frame} and {e.frame}")
            j = first.setdefault(getattr(e, key), i)
            if j != i:
                raise ValueError(f"{index}: {items} {j} and {i}: fields 'group', {field!r}: "
                                 f"expected each {field} of a group once, got group {e.group} "
                                 f"{field} {getattr(e, key)} twice")


def _check_pixels(entries: list[_Entry], smallest: list[int], index: Path) -> None:
    """Refuse keypoints that are all in the corner pixels: normalised coordinates."""
    why = normalised_message(np.stack([e.keypoints for e in entries]), np.array(smallest))
    if why is not None:
        raise ValueError(f"{index}: field 'keypoints': expected u, v in pixels of the image, "
                         f"{why}")


def load_folder(path: str | Path, image_size: int = 64,
                num_joints: int | None = None) -> FolderData:
    """Read a data folder (see the module docstring), resizing images to ``image_size``.

    Every entry is checked (fields, then image paths, then the images) before any
    tensor is made; the checks are listed in the module docstring. A non-square
    image is padded (black, centred) to a square before the resize, its keypoints
    moved with it.

    Args:
        path: the folder.
        image_size: the side the images are resized to.
        num_joints: when given, every entry must have this many keypoints (the body's
            joint count); otherwise every entry must have as many as the first.

    Raises:
        FileNotFoundError: when the folder, its ``annotations.json`` or an image is missing.
        ValueError: on malformed entries or images, unknown fields, entries sharing
            a ``(group, frame)`` or an image, keypoints that are all within
            ``[-1.5, 1.5]`` in images larger than 16 pixels (normalised coordinates,
            not pixels) and ``joints3d`` spanning more than 10 m in an entry
            (millimetres, not metres); the message names the file, the entry index
            (where one entry is at fault) and the field.

    Warns:
        UserWarning: for an entry whose keypoint confidences are all 0.
    """
    image_size = check_positive(image_size, "image_size", "a positive integer", integer=True)
    if num_joints is not None:
        num_joints = check_positive(num_joints, "num_joints", "a positive integer or None",
                                    integer=True)
    root = Path(path)
    if not root.is_dir():
        state = "is not a folder" if root.exists() else "does not exist"
        raise FileNotFoundError(f"data: expected a folder with an annotations.json, got "
                                f"{root}, which {state}")
    index = root / "annotations.json"
    if not index.is_file():
        raise FileNotFoundError(f"data: expected {index} (see the layout in the docs)")
    raw_entries = _read_entries(index)
    counts: dict[str, tuple[int, int]] = {}
    entries = [_check_entry(entry, f"{index}: entry {i}", num_joints, counts, i)
               for i, entry in enumerate(raw_entries)]
    _check_all_or_none(entries, "joints3d", index)
    _check_all_or_none(entries, "extrinsics", index)
    _check_pairs(entries, index)
    resolved_root = root.resolve()
    files = [_image_file(root, resolved_root, e.image, f"{index}: entry {i}")
             for i, e in enumerate(entries)]
    listed: dict[Path, int] = {}
    for i, file in enumerate(files):
        j = listed.setdefault(file, i)
        if j != i:
            raise ValueError(f"{index}: entries {j} and {i}: field 'image': expected each "
                             f"image once, got {file} twice ({entries[j].image!r}, "
                             f"{entries[i].image!r})")
    for i, e in enumerate(entries):
        if not (e.keypoints[:, 2] > 0).any():
            warnings.warn(f"{index}: entry {i} ({e.image}): field 'keypoints': every "
                          "confidence is 0, so the entry's keypoints constrain nothing",
                          UserWarning, stacklevel=2)
    # Every image's header (format, size) before any image is decoded.
    smallest = [min(header.width, header.height) for header in (
        check_image_file(file, _image_source(f"{index}: entry {i}", e.image))
        for i, (e, file) in enumerate(zip(entries, files)))]
    _check_pixels(entries, smallest, index)
    images, kps, confs = [], [], []
    for i, (e, file) in enumerate(zip(entries, files)):
        where = f"{index}: entry {i}"
        image = _decode(file, e.image, where)
        height, width = image.shape[:2]
        side = max(height, width)
        top, left = (side - height) // 2, (side - width) // 2
        if height != width:  # pad to a square, never stretch
            image = cv2.copyMakeBorder(image, top, side - height - top, left,
                                       side - width - left, cv2.BORDER_CONSTANT, value=0)
        image = cv2.resize(image, (image_size, image_size), interpolation=cv2.INTER_AREA)
        images.append(torch.from_numpy(image[..., ::-1].copy()).permute(2, 0, 1).float() / 255)
        shifted = e.keypoints[:, :2] + np.array([left, top], dtype=np.float64)
        xy = pixels_to_normalized(torch.from_numpy(shifted), (side, side)).float()
        conf = torch.from_numpy(e.keypoints[:, 2]).float()
        if not (xy.isfinite().all() and conf.isfinite().all()):
            raise ValueError(f"{where}: field 'keypoints': expected values within float32 "
                             f"once normalised to the {side} x {side} image, got "
                             f"{np.abs(e.keypoints).max():.3g} at most")
        far = ((conf > 0) & (xy.abs() > NORMALIZED_KEYPOINT_BOUND).any(-1)).nonzero()
        if len(far):  # pixels of another image, or a typo: the fit would chase them
            j = int(far[0, 0])
            u, v = (float(x) for x in e.keypoints[j, :2])
            raise ValueError(
                f"{where}: field 'keypoints': row {j}: expected a keypoint within 1.5 image "
                f"sizes of the image ({e.image}, {width} x {height} pixels: |x|, |y| <= "
                f"{NORMALIZED_KEYPOINT_BOUND:g} normalised), got ({u:g}, {v:g}) pixels")
        kps.append(xy)
        confs.append(conf)
    joints3d = extrinsics = view = None
    if entries[0].joints3d is not None:
        joints3d = torch.from_numpy(np.stack([e.joints3d for e in entries]).astype(np.float32))
    if entries[0].extrinsics is not None:
        extrinsics = torch.from_numpy(np.stack([e.extrinsics for e in entries]).astype(
            np.float32))
    if any(e.view is not None for e in entries):
        view = torch.tensor([-1 if e.view is None else e.view for e in entries],
                            dtype=torch.int64)
    return FolderData(torch.stack(images), torch.stack(kps), torch.stack(confs),
                      torch.tensor([group_id(e.group) for e in entries], dtype=torch.int64),
                      torch.tensor([e.frame for e in entries], dtype=torch.int64),
                      joints3d, [e.image for e in entries], view, extrinsics)


def write_folder(
    path: str | Path,
    images: torch.Tensor,
    keypoints: torch.Tensor,
    confidence: torch.Tensor,
    group: torch.Tensor,
    frame: torch.Tensor,
    joints3d: torch.Tensor | None = None,
    view: torch.Tensor | None = None,
    extrinsics: torch.Tensor | None = None,
) -> Path:
    """Write tensors in the folder layout (PNG images, pixel keypoints); returns the folder.

    Args:
        path: a folder that does not exist yet or is empty.
        images: ``(B, 3, H, W)`` RGB in ``[0, 1]``.
        keypoints: ``(B, K, 2)`` normalised image coordinates.
        confidence: ``(B, K)``.
        group: ``(B,)`` integer group ids.
        frame: ``(B,)`` integer frames; no two images share a ``(group, frame)``.
        joints3d: ``(B, K, 3)`` or ``None``.
        view: ``(B,)`` integer cameras of the views of instants, ``-1`` for the frames of
            a clip (as :class:`FolderData`'s ``view``), or ``None``.
        extrinsics: ``(B, 4, 4)`` camera-from-world transforms (with ``view``), or ``None``.

    Raises:
        FileExistsError: when ``path`` holds anything already (an existing data set is
            never replaced nor merged into: write elsewhere, or remove it first), or
            is a file.
        ValueError: when two images share a ``(group, frame)`` (``(group, view)`` for an
            instant), or ``extrinsics`` are given without ``view`` or for a clip's frame
            (:func:`load_folder` would refuse the folder).

    The images are written first and ``annotations.json`` last, through a temporary
    file renamed into place; on an error the files written so far are removed.
    """
    root = Path(path)
    if root.exists() and not root.is_dir():
        raise FileExistsError(f"path: expected a new or empty folder, got {root}, which is "
                              "a file")
    if root.is_dir() and any(root.iterdir()):
        held = sorted(p.name for p in root.iterdir())
        shown = ", ".join(held[:5]) + (", ..." if len(held) > 5 else "")
        raise FileExistsError(f"path: expected a new or empty folder, got {root}, which "
                              f"holds {len(held)} item{'s' if len(held) != 1 else ''} "
                              f"({shown}); write_folder never replaces nor merges into a "
                              "data set: write elsewhere or remove the folder first")
    views = [None] * images.shape[0] if view is None else [
        None if int(v) < 0 else int(v) for v in view]
    if extrinsics is not None and None in views:
        raise ValueError("extrinsics: expected only with a view >= 0 for every image (the "
                         "calibrated views of instants), got "
                         + ("no view" if view is None else "images that are clip frames"))
    _check_pairs([_Entry("", int(group[i]), int(frame[i]), None, None, views[i], None)
                  for i in range(images.shape[0])], "write_folder", "images")
    created = [p for p in (root, root / "images") if not p.exists()]
    (root / "images").mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    try:
        size = images.shape[-2:]
        pixels = normalized_to_pixels(keypoints.double(), tuple(size))
        entries = []
        for i in range(images.shape[0]):
            name = f"images/{int(group[i]):04d}_{int(frame[i]):03d}_{i:05d}.png"  # unique
            rgb = (images[i].permute(1, 2, 0).clamp(0, 1).numpy() * 255).round().astype(np.uint8)
            written.append(root / name)
            if not (
                cv2.imwrite(str(root / name), rgb[..., ::-1])
            ):
                raise OSError(f"path: cannot write the image {root / name}")
            kp = torch.cat([pixels[i], confidence[i, :, None].double()], -1)
            entry = {"image": name, "group": int(group[i]), "frame": int(frame[i]),
                     "keypoints": kp.tolist()}
            if joints3d is not None:
                entry["joints3d"] = joints3d[i].tolist()
            if views[i] is not None:
                entry["view"] = views[i]
            if extrinsics is not None:
                entry["extrinsics"] = extrinsics[i].double().tolist()
            entries.append(entry)
        with atomic_write(root / "annotations.json") as out:
            out.write(json.dumps(entries).encode("utf-8"))
    except BaseException:
        for file in written:
            file.unlink(missing_ok=True)
        for folder in reversed(created):
            try:
                folder.rmdir()
            except OSError:
                pass
        raise
    return root
