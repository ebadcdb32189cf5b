"""The dataset protocol of TexturePose training: one :class:`PoseSample` per image.

A user's data plugs in as any map-style dataset whose items are :class:`PoseSample`
(``torch.utils.data.Dataset`` or a plain sequence); :func:`collate_samples` stacks
them into a :class:`PoseBatch` with a presence mask for every optional label, so that
the losses skip what a sample lacks instead of seeing a made-up value.

Group ids are integers or strings (clip names such as ``"S1_Walking_1"``);
:func:`group_id` turns each into the ``int64`` id a :class:`PoseBatch` carries, and
:class:`~kornia_tpose.training.data.sampler.GroupBatchSampler` groups by the same ids,
so the sampler's windows, the batches and the consistency losses' pairs agree.
"""

from __future__ import annotations

import hashlib
import operator
from collections.abc import Sequence
from dataclasses import dataclass, fields

import torch

from kornia_tpose.core.check import (
    ValueCheckError,
    check_channels_first,
    check_finite,
    check_floating,
    check_range,
    check_shape,
    value_checks_enabled,
)
from kornia_tpose.losses.keypoints import check_normalized_keypoints

__all__ = ["PoseSample", "PoseBatch", "collate_samples", "SampleListDataset", "group_id",
           "IMAGE_RANGE_SLACK"]

#: How far beyond ``[0, 1]`` a sample's image values may go. Images are colours in
#: ``[0, 1]``, the range the texture losses' weights are set for; values up to a
#: quarter beyond (a bicubic resize's overshoot) are accepted, further ones refused:
#: 0-255 images, or images normalised by a mean and a standard deviation, change what
#: the weights mean by a factor of 4 to 255.
IMAGE_RANGE_SLACK = 0.25

_INT64 = 2**63


def _integer(value: object, name: str, what: str) -> int:
    """``value`` as a Python int: ints, numpy integers, one-element integer tensors."""
    if not isinstance(value, (bool, float)) and not (
            isinstance(value, torch.Tensor) and value.dtype == torch.bool):
        try:
            number = operator.index(value)
        except TypeError:
            pass
        else:
            if -_INT64 <= number < _INT64:
                return number
    shown = f"{value!r} ({type(value).__name__})"
    if isinstance(value, torch.Tensor):
        shown = f"a tensor of shape {tuple(value.shape)} and dtype {value.dtype}"
    raise TypeError(f"{name}: expected {what}, got {shown}")


def group_id(group: int | str, name: str = "group") -> int:
    """The ``int64`` id under which a sample's group is batched.

    An integer id (a Python or numpy integer, a one-element integer tensor) is kept as
    it is. A string (a clip name) becomes a negative id, ``-1 - (h >> 1)`` where ``h``
    is the first 8 bytes (little-endian) of the BLAKE2b hash of its UTF-8 text: the same
    in every process and every run (unlike Python's ``hash``), so data-loader workers
    and data-parallel processes agree. A string thus never shares a group with a
    non-negative integer id; two different strings share one with probability
    ``2**-63``.

    Args:
        group: the group id, an integer or a string.
        name: the argument's name, used in the messages.

    Returns:
        The id, an ``int`` in ``[-2**63, 2**63)``.

    Raises:
        TypeError: for anything else (a float, a bool, a tuple...).

    Example:
        >>> group_id(3)
        3
        >>> group_id("S1_Walking_1") == group_id("S1_Walking_1") < 0
        True
    """
    if isinstance(group, str):
        digest = hashlib.blake2b(group.encode("utf-8", "surrogatepass"), digest_size=8)
        return -1 - (int.from_bytes(digest.digest(), "little") >> 1)
    return _integer(group, name, "an integer or a string (a clip name)")

_OPTIONAL = (
    "keypoints",
    "pose",
    "betas",
    "joints3d",
    "vertices",
    "extrinsics",
    "mask",
)


@dataclass
class PoseSample:
    """One image of a person with whatever labels it has.

    Attributes:
        image: ``(C, H, W)`` float image, values in ``[0, 1]`` (within
            :data:`IMAGE_RANGE_SLACK`).
        group: id of the person-group the image belongs to: the clip for monocular
            video, the instant for multi-view; an integer or a string (a clip name
            such as ``"S1_Walking_1"``, batched under :func:`group_id`). Texture and
            shape consistency compare images of the same group only.
        frame: position inside the group (frame number of a clip, camera index of a
            multi-view instant), an integer; the sampler keeps consecutive frames
            together.
        keypoints: ``(K, 2)`` 2D keypoints in normalised image coordinates
            (``[-1, 1]``, see the conventions page), or ``None``.
        keypoint_confidence: ``(K,)`` confidence per keypoint, 0 for a missing one;
            required when ``keypoints`` is given.
        pose: ``(J, 3, 3)`` ground-truth rotation matrices, global orientation first.
        betas: ``(K_b,)`` ground-truth shape coefficients.
        joints3d: ``(J3, 3)`` ground-truth 3D joints (metres, camera frame), or
            ``(J3, 4)`` with a per-joint confidence as the last column (SPIN's ``S``).
        vertices: ``(N, 3)`` ground-truth vertices (metres, camera frame).
        extrinsics: ``(4, 4)`` camera-from-world transform of the view, for
            multi-view mesh consistency with known calibration.
        mask: ``(H, W)`` person mask, 1 on the person (values in ``[0, 1]``).

    Raises:
        ValueCheckError: on image values beyond ``[0, 1]`` by more than
            :data:`IMAGE_RANGE_SLACK` (0-255 or normalised images), keypoints of
            positive confidence beyond
            :data:`~kornia_tpose.losses.keypoints.NORMALIZED_KEYPOINT_BOUND` (keypoints
            in pixels) and mask values outside ``[0, 1]`` (value checks, see
            :mod:`kornia_tpose.core.check`).
        ShapeError, TypeError, ValueError: on labels of the wrong shape or dtype.

    Convention:
        Keypoints are normalised by each image axis: ``u = (x + 1) * W / 2 - 0.5``
        (OpenCV pixel centres, ``grid_sample(align_corners=False)``). ``extrinsics``
        maps world points to the camera frame of the image (x right, y down, z
        forward), ``X_cam = E[:3, :3] @ X_world + E[:3, 3]``.
    """

    image: torch.Tensor
    group: int | str
    frame: int = 0
    keypoints: torch.Tensor | None = None
    keypoint_confidence: torch.Tensor | None = None
    pose: torch.Tensor | None = None
    betas: torch.Tensor | None = None
    joints3d: torch.Tensor | None = None
    vertices: torch.Tensor | None = None
    extrinsics: torch.Tensor | None = None
    mask: torch.Tensor | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.group, str):
            self.group = group_id(self.group)
        self.frame = _integer(self.frame, "frame", "an integer")
        check_floating(self.image, "image")
        check_channels_first(self.image, "image")  # an (H, W, 3) array would pass as C = H
        dims = check_shape(self.image, ["C", "H", "W"], "image")
        _check_image_values(self.image)
        if (self.keypoints is None) != (self.keypoint_confidence is None):
            raise ValueError(
                "keypoint_confidence: expected it exactly when keypoints are given, got "
                f"keypoints={'set' if self.keypoints is not None else None}, "
                f"keypoint_confidence="
                f"{'set' if self.keypoint_confidence is not None else None}"
            )
        if self.keypoints is not None:
            check_floating(self.keypoints, "keypoints")
            check_shape(self.keypoints, ["K", 2], "keypoints", dims)
            check_shape(self.keypoint_confidence, ["K"], "keypoint_confidence", dims)
            # pixels are refused here, where the sample is made, not at the first step
            check_normalized_keypoints(self.keypoints, self.keypoint_confidence > 0)
        specs = {
            "pose": ["J", 3, 3],
            "betas": ["Kb"],
            "joints3d": ["J3", 3],
            "vertices": ["N", 3],
            "extrinsics": [4, 4],
            "mask": ["H", "W"],
        }
        if self.joints3d is not None and self.joints3d.dim() == 2 \
                and self.joints3d.shape[-1] == 4:
            specs["joints3d"] = ["J3", 4]
        for name, spec in specs.items():
            value = getattr(self, name)
            if value is not None:
                check_floating(value, name)
                check_shape(value, spec, name, dims)
        if self.mask is not None:
            check_range(self.mask, "mask", 0.0, 1.0)


def _check_image_values(image: torch.Tensor) -> None:
    """A value check: image values within :data:`IMAGE_RANGE_SLACK` of ``[0, 1]``."""
    if not value_checks_enabled() or image.is_meta or image.numel() == 0:
        return
    low, high = (float(v) for v in torch.aminmax(image.detach()))
    if -IMAGE_RANGE_SLACK <= low and high <= 1 + IMAGE_RANGE_SLACK:
        return
    check_finite(image, "image")
    hint = ("0-255 images are divided by 255" if high > 2 and low >= 0 else
            "images normalised by a mean and a standard deviation are given before it")
    raise ValueCheckError(
        f"image: expected values in [0, 1] (within {IMAGE_RANGE_SLACK}), got values in "
        f"[{low:g}, {high:g}]; {hint}")


@dataclass
class PoseBatch:
    """A batch of :class:`PoseSample`, stacked; see :func:`collate_samples`.

    Attributes:
        images: ``(B, C, H, W)``.
        group: ``(B,)`` int64 group ids, :func:`group_id` of the samples' groups.
        frame: ``(B,)`` int64 positions inside the groups.
        keypoints: ``(B, K, 2)``; samples without keypoints have confidence 0
            everywhere (so every keypoint loss skips them).
        keypoint_confidence: ``(B, K)``.
        pose: a stacked label (as are ``betas``, ``joints3d``, ``vertices``,
            ``extrinsics`` and ``mask``), ``None`` when no sample of the batch has it.
        has_pose: ``(B,)`` bool, which samples carry the label (as are ``has_betas``,
            ``has_joints3d``, ``has_vertices``, ``has_extrinsics`` and ``has_mask``);
            the others hold the identity (``pose``, ``extrinsics``) or zeros, never to
            be used as a label.
    """

    images: torch.Tensor
    group: torch.Tensor
    frame: torch.Tensor
    keypoints: torch.Tensor | None = None
    keypoint_confidence: torch.Tensor | None = None
    pose: torch.Tensor | None = None
    betas: torch.Tensor | None = None
    joints3d: torch.Tensor | None = None
    vertices: torch.Tensor | None = None
    extrinsics: torch.Tensor | None = None
    mask: torch.Tensor | None = None
    has_pose: torch.Tensor | None = None
    has_betas: torch.Tensor | None = None
    has_joints3d: torch.Tensor | None = None
    has_vertices: torch.Tensor | None = None
    has_extrinsics: torch.Tensor | None = None
    has_mask: torch.Tensor | None = None

    def __len__(self) -> int:
        return self.images.shape[0]

    def to(self, device: torch.device | str) -> PoseBatch:
        """Move every tensor to ``device``.

        Args:
            device: the device (a ``torch.device`` or its name).

        Returns:
            A new :class:`PoseBatch` with every tensor on ``device`` (``None`` fields
            stay ``None``).
        """
        moved = {}
        for f in fields(self):
            value = getattr(self, f.name)
            moved[f.name] = value.to(device) if value is not None else None
        return PoseBatch(**moved)


def _stack_optional(
    samples: Sequence[PoseSample], name: str
) -> tuple[torch.Tensor, torch.Tensor] | tuple[None, None]:
    present = [getattr(s, name) is not None for s in samples]
    if not any(present):
        return None, None
    ref = next(getattr(s, name) for s in samples if getattr(s, name) is not None)
    fill = torch.eye(ref.shape[-1], dtype=ref.dtype).expand_as(ref) if name in (
        "pose",
        "extrinsics",
    ) else torch.zeros_like(ref)
    rows = []
    for i, s in enumerate(samples):
        value = getattr(s, name)
        if value is None:
            value = fill
        elif value.shape != ref.shape:
            raise ValueError(
                f"samples[{i}].{name}: expected shape {tuple(ref.shape)} like the other "
                f"samples of the batch, got {tuple(value.shape)}"
            )
        rows.append(value.to(ref.dtype))
    return torch.stack(rows), torch.tensor(present)


def collate_samples(samples: Sequence[PoseSample]) -> PoseBatch:
    """Stack samples into a :class:`PoseBatch` (use as a ``DataLoader``'s ``collate_fn``).

    Args:
        samples: the :class:`PoseSample` of the batch, at least one; their images of
            one shape, each optional label of one shape among the samples that have it.

    Returns:
        The :class:`PoseBatch`, with a ``has_*`` mask for every optional label.

    Raises:
        ValueError: naming ``samples``, on an empty sequence or images of different
            shapes; naming ``samples[i].<label>``, on a label whose shape differs from
            the other samples' (``keypoints`` of another ``K``, ...).
        TypeError: naming ``samples[i]``, on an item that is not a :class:`PoseSample`;
            naming ``samples[i].group``, on a group that is neither an integer nor a
            string.

    Example:
        >>> import torch
        >>> a = PoseSample(torch.rand(3, 8, 8), group=0, betas=torch.ones(10))
        >>> b = PoseSample(torch.rand(3, 8, 8), group=0, frame=1)
        >>> batch = collate_samples([a, b])
        >>> batch.betas.shape, batch.has_betas.tolist(), batch.pose is None
        (torch.Size([2, 10]), [True, False], True)
    """
    if len(samples) == 0:
        raise ValueError("samples: expected at least one PoseSample, got an empty sequence")
    for i, s in enumerate(samples):
        if not isinstance(s, PoseSample):
            raise TypeError(f"samples[{i}]: expected a PoseSample, got {type(s).__name__}")
    shapes = {tuple(s.image.shape) for s in samples}
    if len(shapes) != 1:
        raise ValueError(f"samples: expected images of one shape, got {sorted(shapes)}")
    out: dict[str, torch.Tensor | None] = {
        "images": torch.stack([s.image for s in samples]),
        "group": torch.tensor([group_id(s.group, f"samples[{i}].group")
                               for i, s in enumerate(samples)], dtype=torch.int64),
        "frame": torch.tensor([s.frame for s in samples], dtype=torch.int64),
    }
    keypoints, has_kp = _stack_optional(samples, "keypoints")
    if keypoints is not None:
        conf, _ = _stack_optional(samples, "keypoint_confidence")
        out["keypoints"] = keypoints
        out["keypoint_confidence"] = conf * has_kp[:, None].to(conf.dtype)
    for name in _OPTIONAL[1:]:
        value, present = _stack_optional(samples, name)
        out[name] = value
        out[f"has_{name}"] = present
    return PoseBatch(**out)


class SampleListDataset(torch.utils.data.Dataset):
    """A map-style dataset over a list of :class:`PoseSample` (kept in memory).

    Args:
        samples: the samples (copied into a list).

    Raises:
        TypeError: naming ``samples`` and the index, on an item that is not a
            :class:`PoseSample`.

    Attributes:
        groups: ``group`` of every sample, in order (what
            :class:`~kornia_tpose.training.data.sampler.GroupBatchSampler`
            needs without loading images).
        frames: ``frame`` of every sample.
    """

    def __init__(self, samples: Sequence[PoseSample]) -> None:
        self.samples = list(samples)
        for k, sample in enumerate(self.samples):
            if not isinstance(sample, PoseSample):
                raise TypeError(f"samples: expected PoseSample items, got "
                                f"{type(sample).__name__} at index {k}")
        self.groups = [s.group for s in self.samples]
        self.frames = [s.frame for s in self.samples]

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, index: int) -> PoseSample:
        return self.samples[index]
