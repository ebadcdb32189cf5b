"""The SMPL body layer: model arrays as buffers, explicit keyword-only inputs."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from os import PathLike

import numpy as np
import torch

from kornia_tpose.body.base import BodyBase
from kornia_tpose.body.joints import SMPL_JOINT_NAMES
from kornia_tpose.body.lbs import lbs, stack_blend_dirs, tree_levels
from kornia_tpose.body.output import BodyOutput
from kornia_tpose.body.pose import PoseType, pad_betas, prepare_body_inputs
from kornia_tpose.core.check import check_faces, check_shape, is_index
from kornia_tpose.core.precision import own_precision
from kornia_tpose.geometry.rotations import Rot6dLayout
from kornia_tpose.kernels import KernelCache

__all__ = ["SMPL", "SMPL_JOINT_NAMES"]

def _tensor(value: object, dtype: torch.dtype) -> torch.Tensor:
    array = value.toarray() if hasattr(value, "toarray") else np.asarray(value)
    return torch.as_tensor(np.ascontiguousarray(array)).to(dtype).contiguous()


def _check_vertex_joints(
    vertex_joints: Mapping[str, int] | None, num_vertices: int, joint_names: Sequence[str]
) -> dict[str, int]:
    """The vertex joints as a name -> index dict, each a vertex of the mesh."""
    if vertex_joints is None:
        return {}
    if not isinstance(vertex_joints, Mapping):
        raise TypeError("vertex_joints: expected a mapping joint name -> vertex index, got "
                        f"{type(vertex_joints).__name__}")
    ids = {}
    for name, index in vertex_joints.items():
        if not isinstance(name, str) or name in joint_names:
            raise ValueError(f"vertex_joints: expected names other than the kinematic "
                             f"joints', got {name!r}")
        if not is_index(index) or not 0 <= index < num_vertices:
            raise ValueError(
                f"vertex_joints: the vertex of {name!r} must be an index in [0, "
                f"{num_vertices}) for this mesh, got {index!r} (SMPL_VERTEX_IDS are the "
                "official SMPL mesh's 6890 vertices)")
        ids[name] = int(index)
    return ids


class SMPL(BodyBase):
    """The SMPL body model (Loper et al. 2015) as a stateless layer.

    The forward pass is :func:`kornia_tpose.body.lbs.lbs`; this module holds the model
    arrays as buffers (moved by ``.to(device, dtype)``) and checks the inputs. It owns a
    :class:`~kornia_tpose.kernels.KernelCache` (what the fast paths keep between calls:
    in float32 on the CPU up to two copies of the blend-shape matrix, about 17 MiB each
    for SMPL; results are the same without it). Load an official model file with
    :meth:`from_file` or the synthetic stand-in with
    :func:`kornia_tpose.body.synthetic.synthetic_smpl`.

    Args:
        v_template: ``(N, 3)`` template vertices (T-pose, metres).
        shapedirs: ``(N, 3, K)`` shape blend shapes (the official files' and smplx's
            layout; :attr:`shapedirs` returns the same layout).
        posedirs: ``(N, 3, (J - 1) * 9)`` pose blend shapes (the official files' layout;
            :attr:`posedirs` returns the same layout).
        j_regressor: ``(J, N)`` joint regressor (dense or scipy sparse).
        lbs_weights: ``(N, J)`` skinning weights.
        faces: ``(F, 3)`` vertex indices, counter-clockwise seen from outside.
        parents: ``(J,)`` parent of each joint (``parents[0] = -1``).
        num_betas: keep only the first ``num_betas`` shape components (all by default).
        joint_names: names of the ``J`` joints (SMPL's when ``J = 24``).
        vertex_joints: joints taken at mesh vertices, appended after the ``J``
            kinematic joints in the output, as smplx does: a mapping name -> vertex
            index, e.g. :data:`~kornia_tpose.body.joints.SMPL_VERTEX_IDS` for the
            official SMPL mesh (nose, eyes, ears, toes, heels, finger tips; the 45
            joints of smplx's SMPL). ``None`` (default): the ``J`` joints only.
        dtype: floating dtype of the buffers.

    Raises:
        TypeError: when ``dtype`` is not a floating-point dtype, ``num_betas`` not an
            int or ``None``, or ``vertex_joints`` not a mapping.
        ShapeError: when the arrays' shapes disagree with each other (the sizes
            ``N``, ``J`` and ``K`` above) or ``faces`` is not ``(F, 3)``.
        ValueError: when ``num_betas`` is not in ``1..K``, ``parents`` is not in
            topological order (``0 <= parents[j] < j``), ``joint_names`` has not ``J``
            names, a vertex joint has a kinematic joint's name or a vertex index out
            of ``[0, N)``, or a face index is out of ``[0, N)``.

    Convention:
        Body frame: metres, y up, x towards the body's left, z to the front; the rest
        pose is the T-pose. ``pose`` holds all ``J`` joints, the global orientation
        first (or, as in smplx, ``global_orient`` and ``body_pose``). Output joints are
        the ``J`` kinematic-tree joints, in model order, then the vertex joints in the
        order of ``vertex_joints``; ``joint_names`` names them all.

    Example:
        >>> import torch
        >>> from kornia_tpose.body.synthetic import synthetic_smpl
        >>> smpl = synthetic_smpl()
        >>> out = smpl(pose=torch.zeros(2, 24, 3), betas=torch.zeros(2, 10))
        >>> out.vertices.shape == (2, smpl.num_vertices, 3), out.joints.shape
        (True, torch.Size([2, 24, 3]))
    """

    _regressor_hint = " (add one with add_joint_regressor)"

    def __init__(
        self,
        *,
        v_template: object,
        shapedirs: object,
        posedirs: object,
        j_regressor: object,
        lbs_weights: object,
        faces: object,
        parents: object,
        num_betas: int | None = None,
        joint_names: Sequence[str] | None = None,
        vertex_joints: Mapping[str, int] | None = None,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__()
        if not isinstance(dtype, torch.dtype) or not dtype.is_floating_point:
            raise TypeError(f"dtype: expected a floating-point torch dtype, got {dtype!r}")
        if num_betas is not None and not is_index(num_betas):
            raise TypeError(f"num_betas: expected an int or None, got {num_betas!r}")
        v_template = _tensor(v_template, torch.float64)
        shapedirs = _tensor(shapedirs, torch.float64)
        posedirs = _tensor(posedirs, torch.float64)
        j_regressor = _tensor(j_regressor, torch.float64)
        weights = _tensor(lbs_weights, torch.float64)
        parents = torch.as_tensor(np.asarray(parents).astype(np.int64))
        n, j = v_template.shape[0], parents.shape[0]
        dims = {"N": n, "J": j}
        check_shape(v_template, ["N", 3], "v_template", dims)
        check_shape(shapedirs, ["N", 3, "K"], "shapedirs", dims)
        check_shape(posedirs, ["N", 3, (j - 1) * 9], "posedirs", dims)
        check_shape(j_regressor, ["J", "N"], "j_regressor", dims)
        check_shape(weights, ["N", "J"], "lbs_weights", dims)
        total = shapedirs.shape[-1]
        if num_betas is None:
            num_betas = total
        if not 0 < num_betas <= total:
            raise ValueError(f"num_betas: expected 1..{total} (the model's), got {num_betas}")
        parents = parents.clone()
        parents[0] = -1
        self._parent_list = tuple(int(p) for p in parents.tolist())
        tree_levels(self._parent_list)  # validates the tree
        names = list(joint_names) if joint_names is not None else None
        if names is None:
            names = list(SMPL_JOINT_NAMES) if j == len(SMPL_JOINT_NAMES) else [
                f"joint_{i}" for i in range(j)
            ]
        if len(names) != j:
            raise ValueError(f"joint_names: expected {j} names, got {len(names)}")
        vertex_ids = _check_vertex_joints(vertex_joints, n, names)
        self.joint_names = names + list(vertex_ids)
        self.vertex_joint_names = list(vertex_ids)
        self.num_betas = int(num_betas)
        self.num_joints = int(j)
        self.num_vertices = int(n)

        shapedirs = shapedirs[:, :, :num_betas]
        # Joint regression is linear: regress the template and the shape directions once.
        joint_template = j_regressor @ v_template
        joint_shapedirs = torch.einsum("jn,nck->kjc", j_regressor, shapedirs)
        faces_np = np.asarray(faces).astype(np.int64)
        check_faces(torch.as_tensor(faces_np), n, "faces")

        def buffer(name: str, value: torch.Tensor) -> None:
            self.register_buffer(name, value.to(dtype).contiguous())

        # One coordinate-major matrix (kornia_tpose.body.lbs.stack_blend_dirs): row 0 the
        # template, then the shape and the pose directions, so that the shaped and
        # pose-corrected vertices are one matrix product.
        buffer("blend_dirs", stack_blend_dirs(
            v_template,
            shapedirs.permute(2, 1, 0).reshape(num_betas, 3 * n),
            posedirs.permute(2, 1, 0).reshape(-1, 3 * n),
        ))
        buffer("j_regressor", j_regressor)
        buffer("joint_template", joint_template)
        buffer("joint_shapedirs", joint_shapedirs.reshape(num_betas, j * 3))
        # Stored (J, N): the skinning product wants this operand contiguous.
        buffer("lbs_weights_t", weights.t())
        self.register_buffer("faces", torch.as_tensor(faces_np).contiguous())
        self.register_buffer("parents", parents)
        self.register_buffer("vertex_joint_ids", torch.tensor(
            list(vertex_ids.values()), dtype=torch.long), persistent=False)
        self._kernels = KernelCache()

    @property
    def v_template(self) -> torch.Tensor:
        """``(N, 3)`` the template vertices (a view into ``blend_dirs``)."""
        return self.blend_dirs[0].view(3, self.num_vertices).t()

    @property
    def lbs_weights(self) -> torch.Tensor:
        """``(N, J)`` the skinning weights (a view of the ``(J, N)`` buffer ``lbs_weights_t``)."""
        return self.lbs_weights_t.t()

    @property
    def shapedirs(self) -> torch.Tensor:
        """``(N, 3, K)`` the shape directions, the layout of the ``shapedirs`` argument.

        It is smplx's layout too (``smplx.SMPL.shapedirs``), so
        ``SMPL(shapedirs=model.shapedirs, ...)`` rebuilds the model. A view into the
        coordinate-major ``blend_dirs`` (not contiguous).
        """
        k = self.num_betas
        return self.blend_dirs[1:1 + k].view(k, 3, self.num_vertices).permute(2, 1, 0)

    @property
    def posedirs(self) -> torch.Tensor:
        """``(N, 3, (J - 1) * 9)`` the pose directions, the layout of the ``posedirs`` argument.

        The official files' layout, so that ``SMPL(posedirs=model.posedirs, ...)``
        rebuilds the model. smplx keeps its buffer ``posedirs`` as ``((J - 1) * 9, 3 * N)``
        instead, vertex-major: ``model.posedirs.reshape(3 * N, -1).t()``. A view into
        the coordinate-major ``blend_dirs`` (not contiguous).
        """
        p = self.blend_dirs.shape[0] - 1 - self.num_betas
        rows = self.blend_dirs[1 + self.num_betas:]
        return rows.view(p, 3, self.num_vertices).permute(2, 1, 0)

    # ------------------------------------------------------------------ loading
    @classmethod
    def from_file(
        cls,
        path: str | PathLike[str],
        *,
        num_betas: int | None = None,
        vertex_joints: Mapping[str, int] | None = None,
        dtype: torch.dtype = torch.float32,
    ) -> SMPL:
        """Load an official SMPL model file (``.pkl`` or ``.npz``).

        See :func:`kornia_tpose.body.io.load_smpl_arrays` for the formats and the
        safety of the ``.pkl`` loader; :meth:`from_folder` finds the file of a gender
        in a model folder kept as smplx keeps it.

        Args:
            path: the model file (any gender, any number of shape components).
            num_betas: keep only the first ``num_betas`` shape components.
            vertex_joints: vertex joints to append to the output joints (see
                :class:`SMPL`).
            dtype: floating dtype of the buffers.

        Raises:
            FileNotFoundError: when ``path`` does not exist.
            IsADirectoryError: when ``path`` is a folder (see :meth:`from_folder`).
            SMPLFileError: on an unknown extension, an unreadable file, or missing or
                misshapen arrays.
            UnsafePickleError: when a ``.pkl`` references anything but model arrays.
            ValueError: see :class:`SMPL` (also ``TypeError`` and ``ShapeError``), on
                arguments the model refuses.
        """
        from kornia_tpose.body.io import load_smpl_arrays

        return cls.from_arrays(load_smpl_arrays(path), num_betas=num_betas,
                               vertex_joints=vertex_joints, dtype=dtype)

    @classmethod
    def from_folder(
        cls,
        folder: str | PathLike[str],
        gender: str = "neutral",
        *,
        num_betas: int | None = None,
        vertex_joints: Mapping[str, int] | None = None,
        dtype: torch.dtype = torch.float32,
    ) -> SMPL:
        """Load the model of ``gender`` from a folder laid out as smplx users keep it.

        ``folder`` is the models folder (holding ``smpl/``) or its ``smpl/``
        sub-folder; the file is ``SMPL_NEUTRAL``, ``SMPL_MALE`` or ``SMPL_FEMALE``
        with the extension ``.pkl`` or ``.npz`` (smplx's
        ``smplx.create(folder, model_type="smpl", gender=...)``). See
        :func:`kornia_tpose.body.io.find_smpl_file`.

        Args:
            folder: the models folder (holding ``smpl/``) or its ``smpl/`` sub-folder.
            gender: ``"neutral"``, ``"male"`` or ``"female"`` (any case).
            num_betas: keep only the first ``num_betas`` shape components (all by
                default).
            vertex_joints: vertex joints to append to the output joints (see
                :class:`SMPL`).
            dtype: floating dtype of the buffers.

        Returns:
            The model, as :meth:`from_file` loads it.

        Raises:
            ValueError: on an unknown ``gender``; as :meth:`from_file`.
            FileNotFoundError: when ``folder`` is not a folder or holds no model file
                of ``gender`` (the message names the paths tried and the files found).
            SMPLFileError: as :meth:`from_file`.
            UnsafePickleError: as :meth:`from_file`.

        Example:
            >>> import tempfile, shutil
            >>> from pathlib import Path
            >>> from kornia_tpose.body.synthetic import write_synthetic_model
            >>> with tempfile.TemporaryDirectory() as d:
            ...     (Path(d) / "smpl").mkdir()
            ...     paths = write_synthetic_model(d, gender="female")
            ...     _ = shutil.copy(paths.pkl, Path(d) / "smpl" / "SMPL_FEMALE.pkl")
            ...     SMPL.from_folder(d, "female").num_joints
            24
        """
        from kornia_tpose.body.io import find_smpl_file

        return cls.from_file(find_smpl_file(folder, gender), num_betas=num_betas,
                             vertex_joints=vertex_joints, dtype=dtype)

    @classmethod
    def from_arrays(
        cls,
        arrays: Mapping[str, object],
        *,
        num_betas: int | None = None,
        vertex_joints: Mapping[str, int] | None = None,
        dtype: torch.dtype = torch.float32,
    ) -> SMPL:
        """Build from arrays named as in the official files.

        Args:
            arrays: ``v_template``, ``shapedirs``, ``posedirs``, ``J_regressor``,
                ``weights``, ``f`` and ``kintree_table``.
            num_betas: keep only the first ``num_betas`` shape components.
            vertex_joints: vertex joints to append to the output joints (see
                :class:`SMPL`).
            dtype: floating dtype of the buffers.
        """
        kintree = np.asarray(arrays["kintree_table"]).astype(np.int64)
        return cls(
            v_template=arrays["v_template"],
            shapedirs=arrays["shapedirs"],
            posedirs=arrays["posedirs"],
            j_regressor=arrays["J_regressor"],
            lbs_weights=arrays["weights"],
            faces=arrays["f"],
            parents=kintree[0],
            num_betas=num_betas,
            vertex_joints=vertex_joints,
            dtype=dtype,
        )

    # ------------------------------------------------------------ extra joints
    def add_joint_regressor(self, name: str, regressor: object) -> None:
        """Register an extra joint regressor ``(K, N)`` (for instance H36M's 17 joints).

        Args:
            name: the name to use with
                :meth:`~kornia_tpose.body.base.BodyBase.regress_joints` (a Python identifier).
            regressor: ``(K, N)`` array, tensor or scipy sparse matrix, or the path of a
                ``.npy`` file holding one (see
                :func:`kornia_tpose.body.joints.load_joint_regressor`).

        Raises:
            ValueError: when ``name`` is not a Python identifier or the regressor holds
                NaN or infinite weights; for a path, as
                :func:`~kornia_tpose.body.joints.load_joint_regressor`.
            FileNotFoundError: when the path given does not exist.
            ShapeError: when the regressor is not ``(K, N)``.
        """
        if not isinstance(name, str) or not name.isidentifier():
            raise ValueError(f"name: expected a Python identifier, got {name!r}")
        if isinstance(regressor, (str, PathLike)):
            from kornia_tpose.body.joints import load_joint_regressor

            regressor = load_joint_regressor(regressor, self.num_vertices)
        if isinstance(regressor, torch.Tensor):
            regressor = regressor.detach().cpu()  # a constant of the model, like its buffers
        matrix = _tensor(regressor, self.v_template.dtype).to(self.v_template.device)
        check_shape(matrix, ["K", self.num_vertices], f"regressor {name!r}")
        if not bool(torch.isfinite(matrix).all()):
            row, col = (int(i) for i in torch.nonzero(~torch.isfinite(matrix))[0])
            raise ValueError(
                f"regressor {name!r}: expected finite weights, got "
                f"{int((~torch.isfinite(matrix)).sum())} NaN or infinite (the first at row "
                f"{row}, vertex {col})"
            )
        self._register_regressor(name, matrix)

    # ----------------------------------------------------------------- forward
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

        The pose is given either as ``pose`` (all joints) or, as in smplx, as
        ``global_orient`` and ``body_pose`` (a missing one is the identity, as in
        smplx); both in the representation named by ``pose_type``, never guessed from
        the shape (smplx's ``pose2rot=False`` is ``pose_type="rotmat"``).

        Args:
            pose: all ``J`` joint rotations, the global orientation first:
                ``(B, J, 3)`` axis-angle, ``(B, J, 3, 3)`` rotation matrices or
                ``(B, J, 6)`` 6D, as named by ``pose_type``.
            betas: ``(B, K)`` shape coefficients, ``K <= num_betas`` (missing ones are
                zero); zeros when ``None``.
            transl: ``(B, 3)`` translation added to the posed vertices and joints.
            global_orient: smplx's root rotation, instead of ``pose``: ``(B, 3)`` or
                ``(B, 1, 3)`` axis-angle, ``(B, 1, 3, 3)`` or ``(B, 3, 3)`` matrices,
                ``(B, 6)`` or ``(B, 1, 6)`` 6D.
            body_pose: smplx's other ``J - 1`` joints, instead of ``pose``:
                ``(B, J - 1, D...)`` or flat, e.g. ``(B, 69)`` axis-angle or
                ``(B, 23, 3, 3)`` matrices.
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
                ``pose_type`` names it, ``betas`` not ``(B, K)`` with ``K <= num_betas``,
                ``transl`` not ``(B, 3)``) or the batch sizes differ.
            ValueCheckError: on non-finite values, rotation matrices that are not
                rotations or 6D rotations whose two 3-vectors are zero or parallel (value
                checks, see :mod:`kornia_tpose.core.check`).

        Under ``torch.autocast`` the forward runs in the model's dtype with autocast
        off, its inputs (of any floating dtype, a network's float16 or bfloat16
        outputs) cast to it; the outputs are in the model's dtype and equal the
        forward of the cast inputs outside autocast (see
        :mod:`kornia_tpose.core.precision`). Outside autocast an input of another
        dtype is refused.
        """
        with own_precision(self.blend_dirs) as precision:
            rotmats, betas, transl = prepare_body_inputs(
                self.blend_dirs, pose=pose, betas=betas, transl=transl, pose_type=pose_type,
                rot6d_layout=rot6d_layout, num_joints=self.num_joints,
                num_betas=self.num_betas, global_orient=global_orient, body_pose=body_pose,
                cast_inputs=precision.active,
            )
            betas = pad_betas(betas, self.num_betas)
            posed = lbs(rotmats, betas, self.blend_dirs, self.joint_template,
                        self.joint_shapedirs, self._parent_list, self.lbs_weights,
                        transl=transl, cache=self._kernels)
        out = BodyOutput(
            vertices=posed.vertices,
            joints=posed.joints,
            canonical_vertices=posed.canonical_vertices,
            canonical_joints=posed.canonical_joints,
            rotmats=rotmats,
            betas=betas,
        )
        if self.vertex_joint_ids.numel():
            # (the ids were checked against the mesh when the model was built)
            ids = self.vertex_joint_ids
            out.joints = torch.cat([out.joints, out.vertices.index_select(1, ids)], dim=1)
            out.canonical_joints = torch.cat(
                [out.canonical_joints, out.canonical_vertices.index_select(1, ids)], dim=1)
        return out

    def extra_repr(self) -> str:
        """Sizes shown by ``print(model)``."""
        return (
            f"num_vertices={self.num_vertices}, num_joints={self.num_joints}, "
            f"num_betas={self.num_betas}, faces={tuple(self.faces.shape)}"
            + (f", vertex_joints={len(self.vertex_joint_names)}"
               if self.vertex_joint_names else "")
        )
