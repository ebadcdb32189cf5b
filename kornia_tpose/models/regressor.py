"""HMR-style regression head with iterative error feedback (Kanazawa et al. 2018).

The head maps an image feature vector to body-model parameters: one 6D rotation per
joint (global orientation first), shape coefficients and a weak-perspective camera
``(s, tx, ty)``. It starts from mean parameters and refines them ``iterations``
times with one shared MLP that sees the feature and the current estimate, as in HMR;
TexturePose (paper §3.2) uses the same architecture with 6D rotations.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from kornia_tpose.body.pose import POSE_TYPES, PoseType
from kornia_tpose.core.check import (
    check_choice,
    check_floating,
    check_module_input,
    check_shape,
)
from kornia_tpose.geometry.camera import VectorConvention, WeakPerspectiveCamera
from kornia_tpose.geometry.rotations import (
    Rot6dLayout,
    rot6d_to_rotmat,
    rotmat_to_axis_angle,
    rotmat_to_rot6d,
)

__all__ = ["MeanParameters", "RegressorOutput", "IEFHead", "PoseRegressor", "decode_parameters"]


@dataclass
class MeanParameters:
    """The parameters the iterative error feedback starts from.

    Attributes:
        rotmats: ``(J, 3, 3)`` per-joint rotations, global orientation first.
        betas: ``(K,)`` shape coefficients.
        camera: ``(3,)`` weak-perspective camera ``(s, tx, ty)``.
    """

    rotmats: torch.Tensor
    betas: torch.Tensor
    camera: torch.Tensor

    @classmethod
    def default(
        cls, num_joints: int = 24, num_betas: int = 10, scale: float = 0.9
    ) -> MeanParameters:
        """The rest pose standing upright in front of the camera, mean shape, centred.

        Convention:
            The global orientation is a rotation of pi about x, which turns the body
            frame (y up) into the OpenCV camera frame (y down) with the body facing
            the camera (see the conventions page); every other joint is the identity,
            the betas are zero and the camera is ``(scale, 0, 0)``.

        Args:
            num_joints: ``J``, the number of rotations (the global orientation first).
            num_betas: ``K``, the number of shape coefficients.
            scale: the weak-perspective scale ``s`` of the camera.

        Returns:
            New parameters in the default floating dtype (float32 unless changed).

        Example:
            >>> MeanParameters.default().rotmats[0]
            tensor([[ 1.,  0.,  0.],
                    [ 0., -1.,  0.],
                    [ 0.,  0., -1.]])
        """
        rotmats = torch.eye(3).repeat(num_joints, 1, 1)
        rotmats[0] = torch.diag(torch.tensor([1.0, -1.0, -1.0]))
        return cls(rotmats, torch.zeros(num_betas), torch.tensor([scale, 0.0, 0.0]))

    def pose(self, pose_type: PoseType = "rot6d",
             rot6d_layout: Rot6dLayout = "interleaved") -> torch.Tensor:
        """The mean rotations in the representation named: ``(J, 6)``, ``(J, 3, 3)`` or ``(J, 3)``.

        Args:
            pose_type: ``"rot6d"``, ``"rotmat"`` or ``"axis_angle"``.
            rot6d_layout: the 6D layout, ``"interleaved"`` or ``"columns"`` (used with
                ``"rot6d"`` only).

        Returns:
            The rotations, a new tensor.

        Raises:
            ValueError: when ``pose_type`` or ``rot6d_layout`` is not one of these.
            ValueCheckError: with ``"axis_angle"``, when ``rotmats`` are not rotations
                (a value check).

        Example:
            >>> mean = MeanParameters.default()
            >>> mean.pose("rot6d", "columns")[:2]
            tensor([[ 1.,  0.,  0.,  0., -1.,  0.],
                    [ 1.,  0.,  0.,  0.,  1.,  0.]])
            >>> mean.pose("axis_angle")[0]
            tensor([3.1416, 0.0000, 0.0000])
        """
        check_choice(pose_type, POSE_TYPES, "pose_type")
        if pose_type == "rot6d":
            check_choice(rot6d_layout, ("interleaved", "columns"), "rot6d_layout")
        if pose_type == "rotmat":
            return self.rotmats.clone()
        if pose_type == "rot6d":
            return rotmat_to_rot6d(self.rotmats, rot6d_layout)
        return rotmat_to_axis_angle(self.rotmats)

    def camera_vector(self, convention: VectorConvention = "paper") -> torch.Tensor:
        """The mean camera ``[s, tx, ty]`` in the convention named (``"paper"`` or ``"spin"``).

        Args:
            convention: ``"paper"`` or ``"spin"`` (see
                :meth:`~kornia_tpose.geometry.camera.WeakPerspectiveCamera.to_vector`).

        Returns:
            ``(3,)`` the camera vector.

        Raises:
            ValueError: when ``convention`` is not ``"paper"`` or ``"spin"``.
            ValueCheckError: when ``camera`` has a non-finite or non-positive scale or a
                non-finite translation (a value check).
        """
        return WeakPerspectiveCamera.from_vector(self.camera[None]).to_vector(convention)[0]

    def vector(
        self,
        pose_type: PoseType = "rot6d",
        rot6d_layout: Rot6dLayout = "interleaved",
        camera_convention: VectorConvention = "paper",
    ) -> torch.Tensor:
        """The flat parameter vector ``[pose (J * D), betas (K), camera (3)]`` a head starts from.

        What a regression head adds its output to (HMR's and SPIN's ``init_pose``,
        ``init_shape``, ``init_cam``; the bias of a head that regresses the
        parameters directly), in the pose representation and camera convention of
        the head's output.

        Args:
            pose_type: ``"rot6d"``, ``"rotmat"`` or ``"axis_angle"``.
            rot6d_layout: the 6D layout (used with ``"rot6d"`` only).
            camera_convention: ``"paper"`` or ``"spin"``.

        Returns:
            ``(J * D + K + 3,)`` the vector, in ``rotmats``' dtype.

        Raises:
            ValueError: on an unknown ``pose_type``, ``rot6d_layout`` or
                ``camera_convention``.

        Example:
            >>> MeanParameters.default().vector("rotmat").shape
            torch.Size([229])
        """
        return torch.cat([self.pose(pose_type, rot6d_layout).reshape(-1),
                          self.betas.reshape(-1).to(self.rotmats.dtype),
                          self.camera_vector(camera_convention).reshape(-1).to(self.rotmats.dtype)])


def decode_parameters(
    params: torch.Tensor, num_joints: int, num_betas: int, *, name: str = "params"
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Split a flat parameter vector of :class:`IEFHead` into its rotations, shape and camera.

    What the head does with its last iteration's vector, and what turns any entry of
    the ``iterations`` of :class:`RegressorOutput` into that iteration's parameters.

    Args:
        params: ``(B, 6J + K + 3)`` flat parameter vectors.
        num_joints: ``J``, the number of rotations (24 for SMPL).
        num_betas: ``K``, the number of shape coefficients.
        name: the argument's name in the messages.

    Returns:
        ``(rot6d, rotmats, betas, camera)``: ``(B, J, 6)`` 6D rotations (interleaved),
        ``(B, J, 3, 3)`` the same as matrices (Gram-Schmidt,
        :func:`~kornia_tpose.geometry.rotations.rot6d_to_rotmat`), ``(B, K)`` betas and
        ``(B, 3)`` the weak-perspective camera ``(s, tx, ty)``; slices of ``params``
        (the gradient flows back to it).

    Raises:
        TypeError: ``params`` is not floating point.
        ShapeError: ``params`` is not ``(B, 6J + K + 3)``.
        ValueCheckError: a 6D rotation's two 3-vectors are zero or parallel, which
            has no Gram-Schmidt rotation (a value check, see
            :func:`~kornia_tpose.geometry.rotations.rot6d_to_rotmat`; the index in the
            message is ``(b, joint)``).

    Convention:
        ``params = [rot6d (J * 6, interleaved: R[:, :2] flattened row-major), betas (K),
        camera (3)]``, the global orientation first (:class:`IEFHead`'s layout).

    Example:
        >>> vector = MeanParameters.default().vector("rot6d")[None]
        >>> rot6d, rotmats, betas, camera = decode_parameters(vector, 24, 10)
        >>> rotmats.shape, betas.shape, camera[0]
        (torch.Size([1, 24, 3, 3]), torch.Size([1, 10]), tensor([0.9000, 0.0000, 0.0000]))
    """
    check_floating(params, name)
    j6 = num_joints * 6
    check_shape(params, ["B", j6 + num_betas + 3], name)
    rot6d = params[:, :j6].reshape(-1, num_joints, 6)
    rotmats = rot6d_to_rotmat(rot6d, name=f"{name} (its 6D rotations, (B, J={num_joints}, 6))")
    return rot6d, rotmats, params[:, j6 : j6 + num_betas], params[:, j6 + num_betas :]


@dataclass
class RegressorOutput:
    """What :class:`IEFHead` and :class:`PoseRegressor` return.

    Attributes:
        rot6d: ``(B, J, 6)`` per-joint 6D rotations, ``"interleaved"`` layout, global
            orientation first. Feed to a body model with ``pose_type="rot6d"``.
        rotmats: ``(B, J, 3, 3)`` the same rotations as matrices (Gram-Schmidt).
        betas: ``(B, K)`` shape coefficients.
        camera: ``(B, 3)`` weak-perspective camera ``(s, tx, ty)``
            (``WeakPerspectiveCamera.from_vector``).
        iterations: the flat parameter vector ``(B, 6J + K + 3)`` after each
            refinement iteration, last one last (for deep supervision or inspection).
    """

    rot6d: torch.Tensor
    rotmats: torch.Tensor
    betas: torch.Tensor
    camera: torch.Tensor
    iterations: list[torch.Tensor]


class IEFHead(nn.Module):
    """Iterative error feedback: ``theta_{t+1} = theta_t + MLP([feature, theta_t])``.

    Args:
        feature_dim: the length of the feature vector the backbone returns.
        num_joints: the number of rotations regressed (24 for SMPL).
        num_betas: the number of shape coefficients.
        iterations: refinement steps with shared weights (3 in HMR and TexturePose).
        hidden: width of the two hidden layers (1024 in HMR).
        dropout: dropout after each hidden layer (0.5 in HMR).
        mean: the starting parameters; :meth:`MeanParameters.default` when ``None``.
        init_gain: Xavier gain of the three output layers (0.01 as in HMR); with
            ``0`` the head outputs exactly the mean parameters at initialisation.

    Raises:
        ValueError: when ``feature_dim``, ``num_joints`` or ``iterations`` is below 1
            or ``num_betas`` below 0.
        ShapeError: when ``mean``'s tensors are not ``(J, 3, 3)``, ``(K,)`` and
            ``(3,)``.

    Convention:
        The parameter vector is ``[rot6d (J*6, interleaved), betas (K), camera (3)]``
        and the 6D layout is ``"interleaved"``, i.e. ``R[:, :2]`` flattened row-major.
    """

    def __init__(
        self,
        feature_dim: int,
        num_joints: int = 24,
        num_betas: int = 10,
        iterations: int = 3,
        hidden: int = 1024,
        dropout: float = 0.5,
        mean: MeanParameters | None = None,
        init_gain: float = 0.01,
    ) -> None:
        super().__init__()
        if feature_dim < 1 or iterations < 1 or num_joints < 1 or num_betas < 0:
            raise ValueError(
                "IEFHead: feature_dim, num_joints and iterations must be >= 1 and "
                f"num_betas >= 0, got {feature_dim}, {num_joints}, {iterations}, {num_betas}"
            )
        mean = MeanParameters.default(num_joints, num_betas) if mean is None else mean
        check_shape(mean.rotmats, [num_joints, 3, 3], "mean.rotmats")
        check_shape(mean.betas, [num_betas], "mean.betas")
        check_shape(mean.camera, [3], "mean.camera")
        self.num_joints = num_joints
        self.num_betas = num_betas
        self.iterations = iterations
        self.param_dim = num_joints * 6 + num_betas + 3
        self.register_buffer("init_params", mean.vector("rot6d", "interleaved").float())
        self.fc = nn.Sequential(
            nn.Linear(feature_dim + self.param_dim, hidden),
            nn.ReLU(inplace=True),
            nn.Dropout(dropout),
            nn.Linear(hidden, hidden),
            nn.ReLU(inplace=True),
            nn.Dropout(dropout),
        )
        self.dec_pose = nn.Linear(hidden, num_joints * 6)
        self.dec_betas = nn.Linear(hidden, num_betas)
        self.dec_camera = nn.Linear(hidden, 3)
        for layer in (self.dec_pose, self.dec_betas, self.dec_camera):
            if init_gain == 0:
                nn.init.zeros_(layer.weight)
            else:
                nn.init.xavier_uniform_(layer.weight, gain=init_gain)
            nn.init.zeros_(layer.bias)

    def forward(self, features: torch.Tensor) -> RegressorOutput:
        """Regress parameters from ``features`` ``(B, feature_dim)``.

        Args:
            features: ``(B, feature_dim)`` floating-point feature vectors, of the
                dtype and device of the head's parameters.

        Returns:
            The last iteration's parameters, decoded, and every iteration's flat
            vector.

        Raises:
            TypeError: when ``features`` is not floating point, or not of the dtype
                (outside ``torch.autocast``) and device of the head's parameters.
            ShapeError: when ``features`` is not ``(B, feature_dim)``.
            ValueCheckError: when a regressed 6D rotation's two 3-vectors are zero or
                parallel (no rotation; a value check, see :func:`decode_parameters`).
        """
        check_floating(features, "features")
        check_shape(features, ["B", self.fc[0].in_features - self.param_dim], "features")
        check_module_input(features, self, "features")
        params = self.init_params.to(features.dtype).expand(features.shape[0], -1)
        history = []
        for _ in range(self.iterations):
            hidden = self.fc(torch.cat([features, params], dim=1))
            delta = torch.cat(
                [self.dec_pose(hidden), self.dec_betas(hidden), self.dec_camera(hidden)], dim=1
            )
            params = params + delta
            history.append(params)
        rot6d, rotmats, betas, camera = decode_parameters(
            params, self.num_joints, self.num_betas, name="IEFHead output")
        return RegressorOutput(
            rot6d=rot6d, rotmats=rotmats, betas=betas, camera=camera, iterations=history
        )


class PoseRegressor(nn.Module):
    """A backbone followed by an :class:`IEFHead`: images to body parameters.

    The options from ``num_joints`` on are keyword-only; they are those of the
    :class:`IEFHead`.

    Args:
        backbone: any module mapping images ``(B, C, H, W)`` to features ``(B, D)``.
        feature_dim: ``D``; read from ``backbone.feature_dim`` when ``None``.
        num_joints: ``J``, the number of rotations regressed, the global orientation
            included (24 for SMPL).
        num_betas: ``K``, the number of shape coefficients regressed (``>= 0``).
        iterations: the number of error-feedback refinement steps of the head, with
            shared weights (``>= 1``; 3 in HMR and TexturePose); every step's vector
            is kept in the output's ``iterations``.
        hidden: the width of the head's two hidden layers (HMR: 1024).
        dropout: the drop probability of the dropout after each hidden layer of the
            head (active in training mode only; HMR: 0.5).
        mean: the parameters the refinement starts from: ``rotmats`` ``(J, 3, 3)``,
            ``betas`` ``(K,)`` and ``camera`` ``(3,)`` ``(s, tx, ty)`` in the
            ``"paper"`` convention (stored as float32); when ``None``,
            ``MeanParameters.default(num_joints, num_betas)``: the rest pose upright
            facing the camera, zero betas, camera ``(0.9, 0, 0)``.
        init_gain: the Xavier-uniform gain of the weights of the head's three output
            layers (pose, betas, camera), whose biases start at zero (HMR: 0.01);
            with ``0`` the weights are zero too and the untrained head outputs exactly
            ``mean``.

    Raises:
        ValueError: when ``feature_dim`` is not given and the backbone has no
            ``feature_dim`` attribute, or ``feature_dim``, ``num_joints`` or
            ``iterations`` is below 1 or ``num_betas`` below 0.
        ShapeError: when ``mean``'s tensors are not ``(J, 3, 3)``, ``(K,)`` and
            ``(3,)``.

    Example:
        >>> from kornia_tpose.models import SmallConvBackbone
        >>> model = PoseRegressor(SmallConvBackbone(feature_dim=64), hidden=128)
        >>> out = model(torch.rand(2, 3, 64, 64))
        >>> out.rot6d.shape, out.betas.shape, out.camera.shape
        (torch.Size([2, 24, 6]), torch.Size([2, 10]), torch.Size([2, 3]))
    """

    def __init__(
        self,
        backbone: nn.Module,
        feature_dim: int | None = None,
        *,
        num_joints: int = 24,
        num_betas: int = 10,
        iterations: int = 3,
        hidden: int = 1024,
        dropout: float = 0.5,
        mean: MeanParameters | None = None,
        init_gain: float = 0.01,
    ) -> None:
        super().__init__()
        if feature_dim is None:
            feature_dim = getattr(backbone, "feature_dim", None)
            if feature_dim is None:
                raise ValueError(
                    "feature_dim: the backbone has no `feature_dim` attribute; pass it"
                )
        self.backbone = backbone
        self.feature_dim = int(feature_dim)
        self.head = IEFHead(
            self.feature_dim,
            num_joints=num_joints,
            num_betas=num_betas,
            iterations=iterations,
            hidden=hidden,
            dropout=dropout,
            mean=mean,
            init_gain=init_gain,
        )

    def forward(self, images: torch.Tensor) -> RegressorOutput:
        """Regress body parameters from ``images`` ``(B, C, H, W)``.

        Args:
            images: ``(B, C, H, W)`` floating-point images, as the backbone takes them.

        Returns:
            The head's :class:`RegressorOutput`.

        Raises:
            TypeError: when ``images`` is not floating point; when the features are not
                of the head's dtype and device.
            ShapeError: when ``images`` is not 4-D.
            ValueError: when the backbone does not return a ``(B, feature_dim)``
                tensor for a batch of ``B`` images.
        """
        check_floating(images, "images")
        check_shape(images, ["B", "C", "H", "W"], "images")
        features = self.backbone(images)
        if not isinstance(features, torch.Tensor) or features.dim() != 2:
            got = tuple(features.shape) if isinstance(features, torch.Tensor) else type(features)
            raise ValueError(f"backbone: expected features of shape (B, D), got {got}")
        if tuple(features.shape) != (images.shape[0], self.feature_dim):
            raise ValueError(
                f"backbone: expected features of shape (B={images.shape[0]}, "
                f"{self.feature_dim}) (its feature_dim) for images of shape "
                f"{tuple(images.shape)}, got {tuple(features.shape)}"
            )
        return self.head(features)

