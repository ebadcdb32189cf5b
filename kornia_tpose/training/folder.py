"""A data folder layout for ``kornia-tpose fit`` and ``kornia-tpose demo --data``.

Layout::

    my_data/
      annotations.json
      images/...            (any image files OpenCV reads)

``annotations.json`` is a list with one entry per image::

    {"image": "images/clip0_000.png",     # path relative to the folder
     "group": 0,                          # clip (or instant) id
     "frame": 0,                          # order inside the group
     "keypoints": [[u, v, c], ...],       # pixels, one per body joint (24, SMPL order),
                                          # c = confidence, 0 for a missing keypoint
     "joints3d": [[x, y, z], ...]}        # optional: metres, camera frame (evaluation)

Images should be square crops around the person (they are resized to the size asked
for; keypoints are rescaled with them).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from kornia_tpose.geometry.camera import normalized_to_pixels, pixels_to_normalized

__all__ = ["FolderData", "load_folder", "write_folder"]


@dataclass
class FolderData:
    """The contents of a data folder, as tensors.

    Attributes:
        images: ``(B, 3, S, S)`` RGB in ``[0, 1]``.
        keypoints: ``(B, K, 2)`` normalised image coordinates.
        confidence: ``(B, K)``.
        group: ``(B,)`` int64.
        frame: ``(B,)`` int64.
        joints3d: ``(B, K3, 3)`` or ``None`` when no entry has it.
        names: the image paths, as listed.
    """

    images: torch.Tensor
    keypoints: torch.Tensor
    confidence: torch.Tensor
    group: torch.Tensor
    frame: torch.Tensor
    joints3d: torch.Tensor | None
    names: list[str]


def load_folder(path: str | Path, image_size: int = 64) -> FolderData:
    """Read a data folder (see the module docstring), resizing images to ``image_size``.

    Raises:
        FileNotFoundError: when the folder, its ``annotations.json`` or an image is missing.
        ValueError: on malformed entries (named by their index).
    """
    root = Path(path)
    index = root / "annotations.json"
    if not index.is_file():
        raise FileNotFoundError(f"data: expected {index} (see the layout in the docs)")
    entries = json.loads(index.read_text())
    if not isinstance(entries, list) or not entries:
        raise ValueError(f"{index}: expected a non-empty list of entries")
    images, kps, confs, groups, frames, joints, names = [], [], [], [], [], [], []
    for i, entry in enumerate(entries):
        missing = [k for k in ("image", "group", "keypoints") if k not in entry]
        if missing:
            raise ValueError(f"{index}: entry {i} lacks {missing}")
        file = root / entry["image"]
        image = cv2.imread(str(file), cv2.IMREAD_COLOR)
        if image is None:
            raise FileNotFoundError(f"{index}: entry {i}: cannot read the image {file}")
        height, width = image.shape[:2]
        image = cv2.resize(image, (image_size, image_size), interpolation=cv2.INTER_AREA)
        images.append(torch.from_numpy(image[..., ::-1].copy()).permute(2, 0, 1).float() / 255)
        kp = np.asarray(entry["keypoints"], dtype=np.float64)
        if kp.ndim != 2 or kp.shape[1] != 3:
            raise ValueError(f"{index}: entry {i}: keypoints must be [[u, v, c], ...], got "
                             f"shape {kp.shape}")
        xy = pixels_to_normalized(torch.from_numpy(kp[:, :2]), (height, width))
        kps.append(xy.float())
        confs.append(torch.from_numpy(kp[:, 2]).float())
        groups.append(int(entry["group"]))
        frames.append(int(entry.get("frame", 0)))
        joints.append(entry.get("joints3d"))
        names.append(entry["image"])
    shapes = {k.shape for k in kps}
    if len(shapes) != 1:
        raise ValueError(f"{index}: every entry needs the same number of keypoints, got {shapes}")
    joints3d = None
    if all(j is not None for j in joints):
        joints3d = torch.tensor(np.asarray(joints, dtype=np.float32))
    return FolderData(torch.stack(images), torch.stack(kps), torch.stack(confs),
                      torch.tensor(groups), torch.tensor(frames), joints3d, names)


def write_folder(
    path: str | Path,
    images: torch.Tensor,
    keypoints: torch.Tensor,
    confidence: torch.Tensor,
    group: torch.Tensor,
    frame: torch.Tensor,
    joints3d: torch.Tensor | None = None,
) -> Path:
    """Write tensors in the folder layout (PNG images, pixel keypoints); returns the folder."""
    root = Path(path)
    (root / "images").mkdir(parents=True, exist_ok=True)
    size = images.shape[-2:]
    pixels = normalized_to_pixels(keypoints.double(), tuple(size))
    entries = []
    for i in range(images.shape[0]):
        name = f"images/{int(group[i]):04d}_{int(frame[i]):03d}_{i:05d}.png"
        rgb = (images[i].permute(1, 2, 0).clamp(0, 1).numpy() * 255).round().astype(np.uint8)
        cv2.imwrite(str(root / name), rgb[..., ::-1])
        kp = torch.cat([pixels[i], confidence[i, :, None].double()], -1)
        entry = {"image": name, "group": int(group[i]), "frame": int(frame[i]),
                 "keypoints": kp.tolist()}
        if joints3d is not None:
            entry["joints3d"] = joints3d[i].tolist()
        entries.append(entry)
    (root / "annotations.json").write_text(json.dumps(entries))
    return root
