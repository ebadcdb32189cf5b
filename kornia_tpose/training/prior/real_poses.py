"""A pool of real poses and shapes for the adversarial prior's discriminator (HMR, paper §3.4).

The discriminator (:class:`~kornia_tpose.models.discriminator.PoseShapeDiscriminator`)
learns from real samples against the regressor's predictions
(:mod:`kornia_tpose.losses.adversarial` holds the LSGAN losses);
:class:`RealPoseSampler` draws those real samples from a fixed pool: a tensor, a
MoSh-style ``.npz``, a ``.pt`` file or a dataset.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import get_args

import numpy as np
import torch

from kornia_tpose.body.pose import POSE_TYPES, PoseType, pose_to_rotmat
from kornia_tpose.core.check import (
    ShapeError,
    check_choice,
    check_finite,
    check_floating,
    check_nonnegative,
    check_shape,
)
from kornia_tpose.geometry.rotations import Rot6dLayout

__all__ = ["RealPoseSampler", "RealSamples"]


@dataclass
class RealSamples:
    """A batch of real poses and shapes for the discriminator.

    Attributes:
        rotmats: ``(B, J, 3, 3)`` rotations relative to the parent of the non-root
            joints (23 for SMPL), what
            :class:`~kornia_tpose.models.discriminator.PoseShapeDiscriminator` takes.
        betas: ``(B, K)`` shape coefficients, or ``None`` when the source has none.
    """

    rotmats: torch.Tensor
    betas: torch.Tensor | None


class RealPoseSampler:
    """Draw real poses (and shapes) uniformly, with replacement, from a fixed pool.

    The pool holds poses of **all** the body's joints, the global orientation first
    (``(M, J, 3)`` axis-angle, ``(M, J, 3, 3)`` rotation matrices or ``(M, J, 6)``
    6D, named by ``pose_type``; flat ``(M, J * 3)`` also works, e.g. the 72 values of
    SMPL's pose vector); the global orientation is dropped (``has_root=True``) since
    the discriminator scores relative rotations only. The pool stays in its compact
    representation and is converted per drawn batch.

    Build it from tensors (the constructor), from a dataset of dict-like items
    (:meth:`from_dataset`) or from a ``.npz`` / ``.pt`` file (:meth:`from_file`).

    Args:
        pose: the pool of poses, see above.
        betas: ``(M, K)`` shapes, or ``None``.
        pose_type: ``"axis_angle"``, ``"rotmat"`` or ``"rot6d"``.
        num_joints: ``J``, the number of rotations per pose in ``pose`` (24 for SMPL).
        has_root: whether the first rotation is the global orientation (dropped).
        rot6d_layout: the 6D layout when ``pose_type="rot6d"``: ``"interleaved"`` or
            ``"columns"``.

    Raises:
        TypeError: when ``pose`` or ``betas`` is not a floating-point tensor.
        ValueError: on an unknown ``pose_type`` or ``rot6d_layout``, or a ``pose``
            pool without a pose.
        ShapeError: naming ``pose``, when it is not ``(M, J, ...)`` or ``(M, J * ...)``
            for ``pose_type`` and ``num_joints`` (the message says to pass
            ``has_root=False`` for a pool without the global orientation); naming
            ``betas``, when it is not ``(M, K)``.
        ValueCheckError: on non-finite ``betas`` (value checks, see
            :mod:`kornia_tpose.core.check`; the poses are checked when drawn).

    Example:
        >>> import torch
        >>> sampler = RealPoseSampler(torch.zeros(100, 72), torch.zeros(100, 10))
        >>> real = sampler.sample(8, generator=torch.Generator().manual_seed(0))
        >>> real.rotmats.shape, real.betas.shape
        (torch.Size([8, 23, 3, 3]), torch.Size([8, 10]))
    """

    def __init__(
        self,
        pose: torch.Tensor,
        betas: torch.Tensor | None = None,
        *,
        pose_type: PoseType = "axis_angle",
        num_joints: int = 24,
        has_root: bool = True,
        rot6d_layout: Rot6dLayout = "interleaved",
    ) -> None:
        check_floating(pose, "pose")
        check_choice(pose_type, POSE_TYPES, "pose_type")
        check_choice(rot6d_layout, get_args(Rot6dLayout), "rot6d_layout")
        width = {"axis_angle": (3,), "rotmat": (3, 3), "rot6d": (6,)}[pose_type]
        per_pose = tuple(pose.shape[1:])
        if per_pose not in ((num_joints, *width), (num_joints * math.prod(width),)):
            hint = ""
            rest = num_joints - 1
            if has_root and rest >= 1 and per_pose in ((rest, *width),
                                                       (rest * math.prod(width),)):
                hint = (f"; it holds {rest} rotations per pose: for a pool without the "
                        f"global orientation (such as SMPL's body_pose) pass "
                        f"has_root=False, num_joints={rest}")
            raise ShapeError(
                f"pose: expected shape (M, {num_joints}, {', '.join(map(str, width))}) or "
                f"(M, {num_joints * math.prod(width)}) for pose_type={pose_type!r} and "
                f"num_joints={num_joints}, got {tuple(pose.shape)}{hint}"
            )
        if pose.shape[0] == 0:
            raise ValueError("pose: expected at least one pose in the pool, got 0")
        pose = pose.reshape(pose.shape[0], num_joints, *width)
        if betas is not None:
            check_floating(betas, "betas")
            check_shape(betas, ["M", "K"], "betas", {"M": pose.shape[0]})
            check_finite(betas, "betas")  # drawn as they are (poses are checked per draw)
        self.pose = pose[:, 1:] if has_root else pose
        self.betas = betas
        self.pose_type = pose_type
        self.rot6d_layout = rot6d_layout

    def __len__(self) -> int:
        return self.pose.shape[0]

    @property
    def num_joints(self) -> int:
        """The number of relative rotations per drawn pose (23 for SMPL)."""
        return self.pose.shape[1]

    @property
    def has_betas(self) -> bool:
        """Whether the pool holds shapes (``sample(...).betas`` is then not ``None``).

        Without shapes the discriminator has no real shape to learn from: the
        adversarial prior then leaves the shape's score out
        (:func:`~kornia_tpose.training.prior.adversarial.discriminator_step`'s
        ``shape=False``, which :class:`~kornia_tpose.training.lightning.module.TexturePoseModule`
        passes), instead of teaching it that only the mean shape is real.
        """
        return self.betas is not None

    def sample(
        self,
        batch_size: int,
        *,
        generator: torch.Generator | None = None,
        device: torch.device | str | None = None,
        dtype: torch.dtype = torch.float32,
    ) -> RealSamples:
        """Draw ``batch_size`` pool entries uniformly with replacement.

        Args:
            batch_size: the number of samples.
            generator: an optional CPU ``torch.Generator`` for reproducible draws.
            device: the device of the result (the pool's when ``None``).
            dtype: the floating dtype of the result.

        Returns:
            :class:`RealSamples`.

        Raises:
            ValueError: naming ``batch_size``, when it is not an integer >= 0 (a
                Python or numpy integer, not a bool).
            ValueCheckError: on drawn poses that are not rotations (``"rotmat"``), 6D
                rotations whose two vectors are zero or parallel (``"rot6d"``), or
                non-finite poses (value checks, see :mod:`kornia_tpose.core.check`;
                see :func:`~kornia_tpose.body.pose.pose_to_rotmat`).
        """
        batch_size = check_nonnegative(batch_size, "batch_size", "an integer >= 0",
                                       integer=True)
        index = torch.randint(len(self), (batch_size,), generator=generator)
        pose = self.pose[index.to(self.pose.device)]
        rotmats = pose_to_rotmat(
            pose, self.pose_type, self.num_joints, "pose", self.rot6d_layout
        ).to(device=device or self.pose.device, dtype=dtype)
        betas = None
        if self.betas is not None:
            betas = self.betas[index.to(self.betas.device)]
            betas = betas.to(device=device or self.betas.device, dtype=dtype)
        return RealSamples(rotmats, betas)

    @classmethod
    def from_dataset(
        cls,
        dataset: Iterable[Mapping[str, object]],
        *,
        pose_key: str = "pose",
        betas_key: str | None = "betas",
        pose_type: PoseType = "axis_angle",
        num_joints: int = 24,
        has_root: bool = True,
        rot6d_layout: Rot6dLayout = "interleaved",
    ) -> RealPoseSampler:
        """Collect the pool from a dataset whose items are mappings (one pose each).

        Each item's ``pose_key`` (and ``betas_key`` unless ``None``) is a tensor or
        array of one pose (``(J, 3)``, ``(J * 3,)``, ...) and one shape ``(K,)``.

        Args:
            dataset: the items, mappings (read once, in order).
            pose_key: the key of each item's pose.
            betas_key: the key of each item's shape, or ``None`` for a pool without
                shapes.
            pose_type: as the constructor's.
            num_joints: as the constructor's.
            has_root: as the constructor's.
            rot6d_layout: as the constructor's.

        Returns:
            The :class:`RealPoseSampler` of the items' poses (and shapes), ``float32``.

        Raises:
            KeyError: naming ``dataset`` and the item, when an item lacks ``pose_key``
                or ``betas_key``.
            ValueError: naming ``dataset``, when it has no item; as the constructor.
            ShapeError: naming ``dataset``, the key and the item, when an item's pose or
                shape has another shape than item 0's; as the constructor.
        """
        poses, shapes = [], []

        def same_shape(values: list, k: int, key: str, what: str) -> None:
            if values[-1].shape != values[0].shape:
                raise ShapeError(
                    f"dataset: expected every item's {key!r} ({what}) of item 0's shape "
                    f"{tuple(values[0].shape)}, got {tuple(values[-1].shape)} in item {k}")

        for k, item in enumerate(dataset):
            if pose_key not in item:
                raise KeyError(f"dataset: item {k} has no {pose_key!r} (pose_key)")
            poses.append(torch.as_tensor(np.asarray(item[pose_key]), dtype=torch.float32))
            same_shape(poses, k, pose_key, "pose_key")
            if betas_key is not None:
                if betas_key not in item:
                    raise KeyError(f"dataset: item {k} has no {betas_key!r} (betas_key)")
                shapes.append(torch.as_tensor(np.asarray(item[betas_key]), dtype=torch.float32))
                same_shape(shapes, k, betas_key, "betas_key")
        if not poses:
            raise ValueError("dataset: expected at least one item, got none")
        pose = torch.stack(poses)
        betas = torch.stack(shapes) if shapes else None
        return cls(
            pose,
            betas,
            pose_type=pose_type,
            num_joints=num_joints,
            has_root=has_root,
            rot6d_layout=rot6d_layout,
        )

    @classmethod
    def from_file(
        cls,
        path: str | Path,
        *,
        pose_key: str = "pose",
        betas_key: str | None = "betas",
        pose_type: PoseType = "axis_angle",
        num_joints: int = 24,
        has_root: bool = True,
        rot6d_layout: Rot6dLayout = "interleaved",
    ) -> RealPoseSampler:
        """Load the pool from a ``.npz`` (numpy) or ``.pt`` (a dict of tensors) file.

        ``pose_key`` holds ``(M, ...)`` poses and ``betas_key`` ``(M, K)`` shapes
        (``None`` to load rotations only). For SPIN's ``cmu_mosh.npz`` pass
        ``betas_key="shape"``.

        Args:
            path: the ``.npz`` or ``.pt`` file (a ``.pt`` is loaded with
                ``weights_only=True``).
            pose_key: the array of the poses.
            betas_key: the array of the shapes, or ``None`` for a pool without shapes.
            pose_type: as the constructor's.
            num_joints: as the constructor's.
            has_root: as the constructor's.
            rot6d_layout: as the constructor's.

        Returns:
            The :class:`RealPoseSampler`, ``float32``.

        Raises:
            ValueError: naming ``path``, on another suffix than ``.npz`` and ``.pt``,
                or a ``.pt`` that does not hold a dict; as the constructor.
            KeyError: naming ``path``, when the file has no ``pose_key`` or
                ``betas_key`` (the message lists what it holds).
            FileNotFoundError: when ``path`` does not exist.
            ShapeError: as the constructor.
        """
        path = Path(path)
        if path.suffix == ".npz":
            with np.load(path) as data:
                arrays = {k: torch.from_numpy(np.asarray(data[k])) for k in data.files}
        elif path.suffix == ".pt":
            arrays = torch.load(path, map_location="cpu", weights_only=True)
            if not isinstance(arrays, Mapping):
                raise ValueError(f"path: expected {path} to hold a dict of tensors")
        else:
            raise ValueError(f"path: expected a .npz or .pt file, got {path}")
        for key in (pose_key, betas_key):
            if key is not None and key not in arrays:
                raise KeyError(f"path: {path} has no {key!r}; it holds {sorted(arrays)}")
        betas = None if betas_key is None else torch.as_tensor(arrays[betas_key]).float()
        return cls(
            torch.as_tensor(arrays[pose_key]).float(),
            betas,
            pose_type=pose_type,
            num_joints=num_joints,
            has_root=has_root,
            rot6d_layout=rot6d_layout,
        )
