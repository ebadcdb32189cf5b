"""The Anny body layer: the free MakeHuman-based body behind SMPL's interface."""

from __future__ import annotations

import os
from collections.abc import Mapping

import numpy as np
import torch

from kornia_tpose.body.anny.convert import (
    PHENOTYPE_LABELS,
    convert_anny,
    find_converted,
    load_converted,
)
from kornia_tpose.body.anny.joints import joint_set_regressors
from kornia_tpose.body.anny.lbs import anny_lbs
from kornia_tpose.body.anny.tree import ANNY_JOINT_NAMES, ANNY_PARENTS
from kornia_tpose.body.base import BodyBase
from kornia_tpose.body.output import BodyOutput
from kornia_tpose.body.pose import PoseType, pad_betas, prepare_body_inputs
from kornia_tpose.core.check import check_faces, check_shape
from kornia_tpose.core.precision import own_precision
from kornia_tpose.geometry.rotations import Rot6dLayout
from kornia_tpose.kernels import KernelCache

__all__ = ["AnnyBody", "anny_body"]

_ARRAYS = (
    "v_template", "shapedirs", "joint_template", "joint_shapedirs", "lbs_weights", "faces",
    "uv", "uv_faces", "smpl24_regressor", "keypoint_regressor",
)  # fmt: skip


class AnnyBody(BodyBase):
    """The Anny body (NAVER LABS, MakeHuman assets, CC0) with SMPL's interface.

    The forward pass is :func:`kornia_tpose.body.anny.lbs.anny_lbs`; this module holds
    the converted arrays as buffers and checks the inputs. Build it with
    :func:`anny_body` (converting Anny once when needed) or :meth:`from_file`.

    Attributes:
        faces: ``(F, 3)`` int64 triangles, counter-clockwise seen from outside.
        parents: ``(24,)`` int64, SMPL's tree.
        lbs_weights: ``(N, 24)`` skinning weights (Anny's 104 bones folded onto 24
            joints, see :mod:`kornia_tpose.body.anny.tree`).
        uv: ``(T, 2)`` texture coordinates; ``uv_faces`` ``(F, 3)`` their indices per
            face (the layout has seams: ``T > N``). See :meth:`uv_atlas`.
        joint_names: SMPL's 24 joint names.

    Convention:
        Body frame: metres, y up, x towards the body's left, z to the front. ``pose``
        holds 24 rotations, the global orientation first, relative to a **T-pose**
        (:func:`~kornia_tpose.body.anny.lbs.tpose_rotations`): Anny's own rest pose is
        an A-pose, which the T-pose straightens (arm segments along x). The shape
        coefficients are Anny's six phenotypes linearised about their mean,
        ``beta = 2 (phenotype - 0.5)`` (:mod:`kornia_tpose.body.anny.convert`).

    Args:
        arrays: the converted arrays, as :func:`~kornia_tpose.body.anny.convert.load_converted`
            reads them: ``v_template`` ``(N, 3)``, ``shapedirs`` ``(K, N, 3)``,
            ``joint_template`` ``(24, 3)``, ``joint_shapedirs`` ``(K, 24, 3)``,
            ``lbs_weights`` ``(N, 24)``, ``faces`` and ``uv_faces`` ``(F, 3)``, ``uv``
            ``(T, 2)``, ``smpl24_regressor`` ``(24, N)`` and ``keypoint_regressor``
            ``(23, N)`` (an optional ``anny_version`` string is kept).
        dtype: floating dtype of the buffers.

    Raises:
        TypeError: when ``dtype`` is not a floating-point dtype.
        ValueError: when an array is missing, or a face or UV-face index is out of
            range.
        ShapeError: when the arrays' shapes disagree with each other.
    """

    def __init__(self, arrays: Mapping[str, np.ndarray], *, dtype: torch.dtype = torch.float32):
        super().__init__()
        if not isinstance(dtype, torch.dtype) or not dtype.is_floating_point:
            raise TypeError(f"dtype: expected a floating-point torch dtype, got {dtype!r}")
        missing = [k for k in _ARRAYS if k not in arrays]
        if missing:
            raise ValueError(f"arrays: missing the converted arrays {missing}")
        v_template = torch.as_tensor(np.asarray(arrays["v_template"], dtype=np.float64))
        n = v_template.shape[0]
        shapedirs = torch.as_tensor(np.asarray(arrays["shapedirs"], dtype=np.float64))
        joint_shapedirs = torch.as_tensor(np.asarray(arrays["joint_shapedirs"], np.float64))
        k = shapedirs.shape[0]
        dims = {"N": n, "K": k, "J": len(ANNY_JOINT_NAMES)}
        check_shape(v_template, ["N", 3], "v_template", dims)
        check_shape(shapedirs, ["K", "N", 3], "shapedirs", dims)
        check_shape(joint_shapedirs, ["K", "J", 3], "joint_shapedirs", dims)

        def buffer(name: str, value: object) -> None:
            tensor = torch.as_tensor(np.asarray(value, dtype=np.float64))
            self.register_buffer(name, tensor.to(dtype).contiguous())

        buffer("v_template", v_template)
        buffer("shapedirs", shapedirs.permute(0, 2, 1).reshape(k, 3 * n))
        buffer("joint_template", arrays["joint_template"])
        buffer("joint_shapedirs", joint_shapedirs.reshape(k, -1))
        buffer("lbs_weights", arrays["lbs_weights"])
        buffer("uv", arrays["uv"])
        check_shape(self.lbs_weights, ["N", "J"], "lbs_weights", dims)
        faces = torch.as_tensor(np.asarray(arrays["faces"], dtype=np.int64))
        uv_faces = torch.as_tensor(np.asarray(arrays["uv_faces"], dtype=np.int64))
        check_shape(faces, ["F", 3], "faces", dims)
        check_shape(uv_faces, ["F", 3], "uv_faces", dims)
        check_faces(faces, dims["N"], "faces")
        check_faces(uv_faces, self.uv.shape[0], "uv_faces")
        self.register_buffer("faces", faces.contiguous())
        self.register_buffer("uv_faces", uv_faces.contiguous())
        self.register_buffer("parents", torch.tensor(ANNY_PARENTS, dtype=torch.int64))
        for name, matrix in joint_set_regressors(arrays).items():
            tensor = torch.as_tensor(np.asarray(matrix, dtype=np.float64))
            self._register_regressor(name, tensor.to(dtype).contiguous())
        self.joint_names = list(ANNY_JOINT_NAMES)
        self.phenotype_labels = list(PHENOTYPE_LABELS)
        self.num_joints = len(ANNY_JOINT_NAMES)
        self.num_betas = int(k)
        self.num_vertices = int(n)
        self.anny_version = str(arrays.get("anny_version", "unknown"))
        # What the kernels keep between calls (kornia_tpose.kernels).
        self._kernels = KernelCache()

    @classmethod
    def from_file(
        cls, path: str | os.PathLike[str], *, dtype: torch.dtype = torch.float32
    ) -> AnnyBody:
        """Load a converted file written by :func:`~kornia_tpose.body.anny.convert_anny`.

        Args:
            path: the converted ``.npz`` file.
            dtype: floating dtype of the buffers.

        Raises:
            FileNotFoundError: when ``path`` does not exist.
            ValueError: when the file is a folder, damaged or of another format
                version (see :func:`~kornia_tpose.body.anny.convert.load_converted`).
        """
        return cls(load_converted(path), dtype=dtype)

    def uv_atlas(self, resolution: int):  # noqa: ANN201 - avoid importing texture eagerly
        """The :class:`~kornia_tpose.texture.atlas.UVAtlas` of Anny's UV layout.

        Args:
            resolution: the side of the square texture map, in texels.

        Returns:
            A new :class:`~kornia_tpose.texture.atlas.UVAtlas` built from
            ``uv``, ``uv_faces`` and ``faces``.

        Raises:
            ValueError: when ``resolution`` is not a positive int.
        """
        from kornia_tpose.texture.atlas import UVAtlas

        return UVAtlas.from_arrays(
            self.uv.detach().cpu().double().numpy(),
            self.uv_faces.cpu().numpy(),
            resolution,
            faces=self.faces.cpu().numpy(),
        )

    def forward(
        self,
        *,
        pose: torch.Tensor | None = None,
        betas: torch.Tensor | None = None,
        transl: torch.Tensor | None = None,
        global_orient: torch.Tensor | None = None,
        body_pose: torch.Tensor | None = None,
        pose_type: PoseType = "axis_angle",
        rot6d_layout: Rot6dLayout = "interleaved",
    ) -> BodyOutput:
        """Pose and shape the body.

        The pose is given either as ``pose`` (all 24 joints) or, as smplx users write
        it for SMPL, as ``global_orient`` and ``body_pose`` (a missing one is the
        identity); both in the representation named by ``pose_type``.

        Args:
            pose: the 24 joint rotations relative to the T-pose, the global orientation
                first: ``(B, 24, 3)`` axis-angle, ``(B, 24, 3, 3)`` rotation matrices or
                ``(B, 24, 6)`` 6D, as named by ``pose_type``.
            betas: ``(B, K)`` shape coefficients, ``K <= 6`` (missing ones are zero,
                the mean phenotype); zeros when ``None``.
            transl: ``(B, 3)`` translation added to the posed vertices and joints.
            global_orient: the root rotation, instead of ``pose``: ``(B, 3)`` or
                ``(B, 1, 3)`` axis-angle, ``(B, 1, 3, 3)`` or ``(B, 3, 3)`` matrices,
                ``(B, 6)`` or ``(B, 1, 6)`` 6D.
            body_pose: the other 23 joints, instead of ``pose``: ``(B, 23, D...)`` or
                flat, e.g. ``(B, 69)`` axis-angle.
            pose_type: ``"axis_angle"``, ``"rotmat"`` or ``"rot6d"``.
            rot6d_layout: ``"interleaved"`` or ``"columns"`` (for ``pose_type="rot6d"``).

        Returns:
            :class:`~kornia_tpose.body.output.BodyOutput`; its canonical fields have
            neither the global orientation nor the translation.

        Raises:
            ValueError: on an unknown ``pose_type`` or (with ``"rot6d"``) ``rot6d_layout``;
                when ``pose`` is given with ``global_orient`` or ``body_pose``, or none of
                them is given; when an input is on another device than the model.
            TypeError: when an input is not floating point or (outside ``torch.autocast``)
                not of the model's dtype.
            ShapeError: when an input has the wrong shape (``pose`` not ``(B, J, ...)`` as
                ``pose_type`` names it, ``betas`` not ``(B, K)`` with ``K <= 6``,
                ``transl`` not ``(B, 3)``) or the batch sizes differ.
            ValueCheckError: on non-finite values, rotation matrices that are not
                rotations or 6D rotations whose two 3-vectors are zero or parallel (value
                checks, see :mod:`kornia_tpose.core.check`).

        Under ``torch.autocast`` the forward runs in the model's dtype with autocast
        off, its inputs cast to it, as :meth:`kornia_tpose.body.SMPL.forward` does
        (see :mod:`kornia_tpose.core.precision`).
        """
        with own_precision(self.v_template) as precision:
            rotmats, betas, transl = prepare_body_inputs(
                self.v_template, pose=pose, betas=betas, transl=transl, pose_type=pose_type,
                rot6d_layout=rot6d_layout, num_joints=self.num_joints,
                num_betas=self.num_betas, global_orient=global_orient, body_pose=body_pose,
                cast_inputs=precision.active,
            )
            k = betas.shape[1]
            out = anny_lbs(
                rotmats,
                betas,
                self.v_template,
                self.shapedirs[:k],
                self.joint_template,
                self.joint_shapedirs[:k],
                self.lbs_weights,
                transl=transl,
                cache=self._kernels,
            )
        betas = pad_betas(betas, self.num_betas)
        return BodyOutput(
            vertices=out.vertices,
            joints=out.joints,
            canonical_vertices=out.canonical_vertices,
            canonical_joints=out.canonical_joints,
            rotmats=rotmats,
            betas=betas,
        )

    def extra_repr(self) -> str:
        """Sizes shown by ``print(model)``."""
        return (
            f"num_vertices={self.num_vertices}, num_joints={self.num_joints}, "
            f"num_betas={self.num_betas}, faces={tuple(self.faces.shape)}, "
            f"anny={self.anny_version}"
        )


def anny_body(
    *,
    dtype: torch.dtype = torch.float32,
    folder: str | os.PathLike[str] | None = None,
    progress: bool = True,
) -> AnnyBody:
    """The Anny body, converting the ``anny`` package's model on first use.

    Args:
        dtype: floating dtype of the buffers.
        folder: where converted files live; :func:`~.convert.cache_dir` when ``None``
            (``$KORNIA_TPOSE_CACHE`` or ``~/.cache/kornia_tpose``).
        progress: announce a first-run conversion and show its progress.

    Raises:
        ImportError: when no converted file exists and ``anny`` is not installed (the
            message names ``pip install kornia-tpose[anny]``).
    """
    path = find_converted(folder)
    if path is None:
        path = convert_anny(folder, progress=progress)
    return AnnyBody.from_file(path, dtype=dtype)
