"""The multi-view mesh-consistency loss ``||M_i - M_j||`` (paper §3.4, Eq. 6)."""

from __future__ import annotations

import torch
from torch import nn

from kornia_tpose.core.check import (
    check_finite,
    check_floating,
    check_rotation,
    check_same_device,
    check_shape,
)
from kornia_tpose.core.display import settings_repr
from kornia_tpose.geometry.transforms import to_view
from kornia_tpose.losses.pairs import (
    PairMode,
    check_group,
    check_pairs,
    first_in_group,
    pairwise_penalty,
)
from kornia_tpose.losses.penalties import Penalty, check_penalty
from kornia_tpose.losses.reduction import Reduction, check_reduction

__all__ = ["MeshConsistencyLoss", "mesh_consistency_loss", "meshes_in_first_view"]



def meshes_in_first_view(
    vertices: torch.Tensor,
    group: torch.Tensor,
    rotation: torch.Tensor,
    translation: torch.Tensor | None = None,
) -> torch.Tensor:
    """Move each posed mesh into the camera frame of the first view of its group.

    Convention:
        Extrinsics are world-to-camera, ``X_cam = R X_world + t`` (see
        :mod:`kornia_tpose.geometry.transforms`). ``vertices[b]`` are in camera
        ``b``'s frame; the result holds them in the frame of camera ``f``, the first
        batch element of ``b``'s group (``X_f = R_f R_b^T (X_b - t_b) + t_f``, with
        :func:`~kornia_tpose.geometry.transforms.to_view`). ``translation=None``
        means zero translations (rotation-only extrinsics).

    Args:
        vertices: ``(B, N, 3)`` posed vertices, each in its own camera frame.
        group: ``(B,)`` integer group ids (the views of one instant).
        rotation: ``(B, 3, 3)`` world-to-camera rotations of the views.
        translation: ``(B, 3)`` world-to-camera translations, or ``None``.

    Returns:
        ``(B, N, 3)`` vertices in the first view's frame of each group.

    Raises:
        TypeError: when ``vertices`` is not a floating-point tensor, ``rotation`` or
            ``translation`` not one of its dtype, or ``group`` not an integer tensor.
        ShapeError: when ``vertices`` is not ``(B, N, 3)``, or ``group``, ``rotation``
            or ``translation`` not ``(B,)``, ``(B, 3, 3)``, ``(B, 3)``.
        ValueError: when the tensors are on different devices or ``group`` is on the
            meta device.
        ValueCheckError: on non-finite vertices or translations, or rotations that are
            not (value checks, see :mod:`kornia_tpose.core.check`).
    """
    check_floating(vertices, "vertices")
    dims = check_shape(vertices, ["B", "N", 3], "vertices")
    check_group(group, dims["B"])
    check_floating(rotation, "rotation", vertices.dtype)
    check_shape(rotation, ["B", 3, 3], "rotation", dims)
    if translation is None:
        translation = vertices.new_zeros(dims["B"], 3)
    check_floating(translation, "translation", vertices.dtype)
    check_shape(translation, ["B", 3], "translation", dims)
    check_same_device({"vertices": vertices, "group": group, "rotation": rotation,
                       "translation": translation})
    # Value checks: a zero "rotation" collapses every mesh onto one point (loss 0).
    check_finite(vertices, "vertices")
    check_rotation(rotation, "rotation")
    check_finite(translation, "translation")
    first = first_in_group(group)
    return to_view(vertices, rotation, translation, rotation[first], translation[first])


def mesh_consistency_loss(
    vertices: torch.Tensor,
    group: torch.Tensor,
    *,
    rotation: torch.Tensor | None = None,
    translation: torch.Tensor | None = None,
    center: bool = False,
    pairs: PairMode = "all",
    penalty: Penalty = "l1",
    eps: float = 1e-3,
    reduction: Reduction = "mean",
) -> torch.Tensor:
    """Mesh consistency: the mean per-vertex penalty ``rho(M_i - M_j)`` within each group.

    Without extrinsics, ``vertices`` are the **canonical** meshes
    (``BodyOutput.canonical_vertices``: no global orientation), which agree across
    the views of one instant and are compared directly. With known extrinsics
    (``rotation``, and optionally ``translation``), ``vertices`` are the **posed**
    meshes, each in its own camera frame; they are first moved into the frame of the
    first view of their group (:func:`meshes_in_first_view`). ``center=True``
    subtracts each mesh's centroid before comparing (after the change of frame), for
    predictions whose translation is unknown (a weak-perspective camera gives no
    depth).

    Convention:
        Posed meshes are compared as rigid copies of one body: what the extrinsics
        move must be where the body is in each camera. A body model's
        ``BodyOutput.vertices`` are rotated about the root joint, which stays where
        the model puts it (SMPL's pelvis is not at the origin), so the views of one
        true pose differ by more than the extrinsics: the term is millimetres at the
        ground truth and pulls a fit away from it. Pass them **about the root**,
        ``out.vertices - out.joints[:, :1]``, with the rotations (what
        :func:`~kornia_tpose.training.loss_inputs.body_loss_inputs` does), or set
        ``center=True``. With translations the meshes must be in each camera's frame
        in metres (a perspective fit's, not a weak-perspective prediction).

    ``L = sum_(i,j) sum_(n,d) rho(M_ind - M_jnd) / (3 N P)``: the mean over the ``P``
    pairs of :func:`~kornia_tpose.losses.pairs.group_pairs`, the ``N`` vertices and
    the 3 coordinates. No pair gives ``0`` with a zero gradient.

    With ``reduction="none"`` the result is ``(P,)``, one value per pair ``(i, j)`` of
    :func:`~kornia_tpose.losses.pairs.group_pairs` (in its order):
    ``sum_(n,d) rho(M_ind - M_jnd) / (3 N)``, the meshes compared as above (with
    extrinsics, in the frame of the group's first view). Every pair has the same
    ``3 N`` elements, so their plain mean is the ``"mean"`` value (no pair: ``(0,)``).

    Args:
        vertices: ``(B, N, 3)`` canonical meshes, or posed meshes with extrinsics (about
            the root joint, see the convention).
        group: ``(B,)`` integer group ids.
        rotation: optional ``(B, 3, 3)`` world-to-camera rotations of the views.
        translation: optional ``(B, 3)`` world-to-camera translations (needs
            ``rotation``).
        center: subtract the per-mesh centroid before comparing.
        pairs: ``"all"`` or ``"consecutive"``.
        penalty: ``"l1"`` (default), ``"l2"`` (squared) or ``"charbonnier"``.
        eps: the Charbonnier width (metres).
        reduction: ``"mean"`` (the scalar above) or ``"none"``: ``(P,)`` per pair.

    Returns:
        A scalar tensor, or ``(P,)`` with ``reduction="none"``.

    Raises:
        TypeError: when ``vertices`` is not a floating-point tensor, ``rotation`` or
            ``translation`` not one of its dtype, or ``group`` not an integer tensor.
        ShapeError: when ``vertices`` is not ``(B, N, 3)``, or ``group``, ``rotation``
            or ``translation`` not ``(B,)``, ``(B, 3, 3)``, ``(B, 3)``.
        ValueError: on a ``reduction``, ``pairs`` or ``penalty`` not listed above, an
            ``eps`` that is not finite and > 0 with ``"charbonnier"``, a
            ``translation`` without ``rotation``, a ``group`` on the meta device, or
            tensors on different devices.
        ValueCheckError: on non-finite vertices or translations, or rotations that are
            not (value checks, see :mod:`kornia_tpose.core.check`).

    Example:
        >>> import torch
        >>> meshes = torch.zeros(3, 4, 3)
        >>> meshes[1] += 0.3
        >>> mesh_consistency_loss(meshes, torch.tensor([0, 0, 1]))
        tensor(0.3000)
        >>> mesh_consistency_loss(meshes, torch.tensor([0, 0, 0]), reduction="none")
        tensor([0.3000, 0.0000, 0.3000])
    """
    check_reduction(reduction)
    check_floating(vertices, "vertices")
    dims = check_shape(vertices, ["B", "N", 3], "vertices")
    check_group(group, dims["B"])
    check_same_device({"vertices": vertices, "group": group})
    check_finite(vertices, "vertices")  # a value check, see kornia_tpose.core.check
    if rotation is not None:
        vertices = meshes_in_first_view(vertices, group, rotation, translation)
    elif translation is not None:
        raise ValueError("translation: given without rotation; pass both extrinsics")
    if center:
        vertices = vertices - vertices.mean(dim=1, keepdim=True)
    return pairwise_penalty(vertices, group, pairs=pairs, penalty=penalty, eps=eps,
                            reduction=reduction)


class MeshConsistencyLoss(nn.Module):
    """Module form of :func:`mesh_consistency_loss`; stores only its options.

    Args:
        center: subtract the per-mesh centroid before comparing.
        pairs: ``"all"`` (default) or ``"consecutive"``.
        penalty: ``"l1"`` (default), ``"l2"`` (squared) or ``"charbonnier"``.
        eps: the Charbonnier width (metres).
        reduction: ``"mean"`` (default) or ``"none"``.

    Raises:
        ValueError: when ``pairs``, ``penalty`` or ``reduction`` is not one of these,
            or ``eps`` is not finite and > 0 with ``"charbonnier"``.
    """

    def __init__(
        self,
        *,
        center: bool = False,
        pairs: PairMode = "all",
        penalty: Penalty = "l1",
        eps: float = 1e-3,
        reduction: Reduction = "mean",
    ) -> None:
        super().__init__()
        check_pairs(pairs)
        check_penalty(penalty, eps)
        check_reduction(reduction)
        self.center = center
        self.pairs = pairs
        self.penalty = penalty
        self.eps = eps
        self.reduction = reduction

    def extra_repr(self) -> str:
        """The settings shown by ``print(module)``."""
        return settings_repr(center=self.center, pairs=self.pairs, penalty=self.penalty,
                             eps=self.eps, reduction=self.reduction)

    def forward(
        self,
        vertices: torch.Tensor,
        group: torch.Tensor,
        rotation: torch.Tensor | None = None,
        translation: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """See :func:`mesh_consistency_loss`.

        Args:
            vertices: ``(B, N, 3)`` canonical meshes, or posed meshes with extrinsics.
            group: ``(B,)`` integer group ids.
            rotation: optional ``(B, 3, 3)`` world-to-camera rotations of the views.
            translation: optional ``(B, 3)`` world-to-camera translations (needs
                ``rotation``).

        Raises:
            TypeError: when ``vertices`` is not a floating-point tensor, ``rotation``
                or ``translation`` not one of its dtype, or ``group`` not an integer
                tensor.
            ShapeError: when ``vertices`` is not ``(B, N, 3)``, or ``group``,
                ``rotation`` or ``translation`` not ``(B,)``, ``(B, 3, 3)``, ``(B, 3)``.
            ValueError: on a ``translation`` without ``rotation``, a ``group`` on the
                meta device, or tensors on different devices.
            ValueCheckError: on non-finite vertices or translations, or rotations that
                are not (value checks).
        """
        return mesh_consistency_loss(
            vertices,
            group,
            rotation=rotation,
            translation=translation,
            center=self.center,
            pairs=self.pairs,
            penalty=self.penalty,
            eps=self.eps,
            reduction=self.reduction,
        )
