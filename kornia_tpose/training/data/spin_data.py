"""SPIN's preprocessed annotation files (``.npz``) as a TexturePose dataset.

SPIN (Kolotouros et al. 2019) and the code derived from it store each dataset split
as one ``.npz`` with, per image ``i``:

* ``imgname[i]``: the image path, relative to the dataset's image root;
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
  :func:`~kornia_tpose.training.data.dataset.group_id`), otherwise the image's
  folder (one video sequence per folder as SPIN's datasets store them, with the
  frames in file order).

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
from kornia_tpose.training.data.dataset import PoseSample
from kornia_tpose.training.data.image_files import decode_image, read_errors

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
            malformed; no image. Each message names the file, and the field.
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
        out = {"imgname": names.astype(str),
               "center": _field(data, "center", path, [2], n),
               "scale": _field(data, "scale", path, [], n),
               "part": _field(data, "part", path, [24, 3], n)}
        if (out["scale"] <= 0).any():
            raise ValueError(f"{path}: field 'scale': expected positive box scales, got "
                             f"{out['scale'].min()}")
        if (out["part"][..., 2] < 0).any():
            raise ValueError(f"{path}: field 'part': expected confidences >= 0")
        for name, shape in (("S", [24, 4]), ("pose", [72]), ("shape", [10]), ("group", []),
                            ("has_smpl", [])):
            if name in data:
                strings = name == "group" and data[name].dtype.kind in "US"  # clip names
                out[name] = _field(data, name, path, shape, n, "s" if strings else "f")
        if "group" in out and out["group"].dtype.kind == "S":
            out["group"] = out["group"].astype(str)
        if ("group" in out and out["group"].dtype.kind == "f"
                and not np.array_equal(out["group"], np.round(out["group"]))):
            raise ValueError(f"{path}: field 'group': expected integer ids")
        if "has_smpl" in out and not np.isin(out["has_smpl"], (0.0, 1.0)).all():
            bad = np.unique(out["has_smpl"][~np.isin(out["has_smpl"], (0.0, 1.0))])
            raise ValueError(f"{path}: field 'has_smpl': expected 0 or 1 per image, got "
                             f"{bad[:5].tolist()}")
    if "S" in required and not (out["S"][:, _PELVIS, 3] > 0).any():
        raise ValueError(f"{path}: field 'S': expected 3D joints with the pelvis (SPIN joint "
                         f"{_PELVIS}, the root every 3D metric centres on) in some image, got "
                         "confidence 0 for it in every image")
    return out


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

    Raises:
        FileNotFoundError: when the file or ``image_root`` is missing.
        ValueError: see :func:`read_spin_npz`.

    Attributes:
        groups: the group id of every image (what
            :class:`~kornia_tpose.training.data.sampler.GroupBatchSampler` needs).
        frames: the order of every image within its group.
    """

    def __init__(self, npz: str | Path, image_root: str | Path, image_size: int = 224,
                 labels: str = "keypoints", required: Sequence[str] = ()) -> None:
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
            if relative.is_absolute() or name.startswith(("/", "\\")) or ".." in relative.parts:
                raise ValueError(f"{self.path}: field 'imgname': entry {index}: expected a path "
                                 f"inside image_root without '..', got {name!r}")
        if "group" in self.data:
            self.groups = [str(g) if isinstance(g, str) else int(g)
                           for g in self.data["group"].tolist()]
        else:
            folders: dict[str, int] = {}
            self.groups = [folders.setdefault(str(Path(n).parent), len(folders)) for n in names]
        seen: dict[int, int] = {}
        self.frames = []
        for g in self.groups:
            self.frames.append(seen.get(g, 0))
            seen[g] = self.frames[-1] + 1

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
