"""The 2D keypoint reprojection loss ``||x - x_gt||`` (paper §3.4, Eq. 5)."""

from __future__ import annotations

import torch
from torch import nn

from kornia_tpose.core.check import (
    ValueCheckError,
    check_finite,
    check_floating,
    check_range,
    check_same_device,
    check_shape,
    value_checks_enabled,
)
from kornia_tpose.core.display import settings_repr
from kornia_tpose.geometry.camera_model import CameraLike, as_camera, check_camera_batch
from kornia_tpose.losses.penalties import Penalty, apply_penalty, check_penalty
from kornia_tpose.losses.reduction import Reduction, check_reduction, reduce_loss

__all__ = ["KeypointLoss", "keypoint_loss", "split_keypoints", "NORMALIZED_KEYPOINT_BOUND",
           "check_normalized_keypoints"]

#: The largest ``|x|`` or ``|y|`` a keypoint that counts (confidence > 0) may have, in
#: normalised image coordinates: 4 is one and a half image sizes beyond an edge. Larger
#: values are keypoints in pixels (``pixels_to_normalized`` converts them), which would
#: otherwise train with a loss of thousands.
NORMALIZED_KEYPOINT_BOUND = 4.0


def split_keypoints(
    keypoints: torch.Tensor, confidence: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Separate 2D keypoints from their confidences.

    Accepts keypoints ``(B, K, 2)`` with ``confidence`` ``(B, K)`` (or ``None``: every
    keypoint has confidence 1), or SPIN-style keypoints ``(B, K, 3)`` whose last
    column is the confidence (then ``confidence`` must be ``None``).

    Args:
        keypoints: ``(B, K, 2)`` keypoints, or ``(B, K, 3)`` with the confidence last.
        confidence: ``(B, K)`` confidences of ``(B, K, 2)`` keypoints, or ``None``.

    Returns:
        ``(xy (B, K, 2), confidence (B, K))``.

    Raises:
        TypeError: when ``keypoints`` is not a floating-point tensor or ``confidence``
            not one of its dtype.
        ValueError: when ``keypoints`` is not ``(B, K, 2)`` or ``(B, K, 3)``, when
            ``confidence`` is given with ``(B, K, 3)`` keypoints, or when it is on
            another device.
        ShapeError: when ``confidence`` is not ``(B, K)``.

    Example:
        >>> import torch
        >>> xy, conf = split_keypoints(torch.tensor([[[0.1, 0.2, 0.0]]]))
        >>> xy, conf
        (tensor([[[0.1000, 0.2000]]]), tensor([[0.]]))
    """
    check_floating(keypoints, "keypoints")
    if keypoints.dim() != 3 or keypoints.shape[-1] not in (2, 3):
        raise ValueError(
            "keypoints: expected shape (B, K, 2), or (B, K, 3) with the confidence as the "
            f"last column, got {tuple(keypoints.shape)}"
        )
    dims = check_shape(keypoints, ["B", "K", keypoints.shape[-1]], "keypoints")
    if keypoints.shape[-1] == 3:
        if confidence is not None:
            raise ValueError(
                "confidence: keypoints of shape (B, K, 3) already hold the confidence in "
                "their last column; pass confidence=None or keypoints of shape (B, K, 2)"
            )
        return keypoints[..., :2], keypoints[..., 2]
    if confidence is None:
        return keypoints, keypoints.new_ones(keypoints.shape[:2])
    check_floating(confidence, "confidence", keypoints.dtype)
    check_shape(confidence, ["B", "K"], "confidence", dims)
    check_same_device({"keypoints": keypoints, "confidence": confidence})
    return keypoints, confidence


def keypoint_loss(
    points: torch.Tensor,
    keypoints: torch.Tensor,
    confidence: torch.Tensor | None = None,
    *,
    camera: CameraLike | None = None,
    penalty: Penalty = "l2",
    eps: float = 1e-3,
    reduction: Reduction = "mean",
) -> torch.Tensor:
    r"""Reprojection loss of 3D joints against 2D keypoints with confidences.

    With a ``camera``, ``points`` are 3D joints ``(B, K, 3)`` projected to normalised
    image coordinates by the camera's
    :meth:`~kornia_tpose.geometry.camera_model.Camera.project`: ``x = s Π(R X) + t``
    for a :class:`~kornia_tpose.geometry.camera.WeakPerspectiveCamera`; for a kornia
    ``PinholeCamera`` its pixels ``(u, v)`` normalised by its own image size,
    ``x = (u + 0.5) * 2 / W - 1``, ``y = (v + 0.5) * 2 / H - 1`` with
    ``(H, W) = (camera.height, camera.width)`` (see
    :class:`~kornia_tpose.geometry.camera_model.PinholeAdapter`). Without a camera,
    ``points`` are already projected ``(B, K, 2)``, in normalised coordinates.

    .. math::

        L = \frac{\sum_{b,k} c_{bk} \sum_{d \in \{x, y\}} \rho(x_{bkd} - x^{gt}_{bkd})}
                 {\sum_{b,k} c_{bk}},

    the confidence-weighted mean, over the keypoints, of the penalty summed over the
    two coordinates. A confidence of 0 marks a missing keypoint; with no confidence
    at all the loss is ``0`` with a zero gradient.

    With ``reduction="none"`` the result is ``(B,)``: each sample's loss alone,
    ``L_b = sum_k c_bk sum_d rho(.) / sum_k c_bk`` (the value of the sample as a batch
    of one; ``0`` for a sample without confidence). The mean is their weighted mean
    ``L = sum_b C_b L_b / sum_b C_b`` with the weights ``C_b = sum_k c_bk``.

    Convention:
        Keypoints are in normalised image coordinates (``-1``/``+1`` the image
        edges, see :func:`~kornia_tpose.geometry.camera.pixels_to_normalized`), never
        in pixels: keypoints in pixels of an image ``(H, W)`` are converted with
        ``pixels_to_normalized(keypoints, (H, W))``, with a pinhole camera of that
        size. Keypoints that count with ``|x|`` or ``|y|`` above
        :data:`NORMALIZED_KEYPOINT_BOUND` (4: pixels, not normalised coordinates)
        are refused.

    Args:
        points: ``(B, K, 3)`` joints (with ``camera``) or ``(B, K, 2)`` projections.
        keypoints: ``(B, K, 2)``, or ``(B, K, 3)`` with the confidence as the last
            column (see :func:`split_keypoints`).
        confidence: ``(B, K)`` non-negative confidences, or ``None``.
        camera: the cameras of the frames (a
            :class:`~kornia_tpose.geometry.camera.WeakPerspectiveCamera`, a kornia
            ``PinholeCamera`` or any :class:`~kornia_tpose.geometry.camera_model.Camera`,
            batch ``B``), or ``None``.
        penalty: ``"l2"`` (squared, default), ``"l1"`` or ``"charbonnier"``.
        eps: the Charbonnier width (normalised units).
        reduction: ``"mean"`` (the scalar above) or ``"none"``: ``(B,)`` per sample.

    Returns:
        A scalar tensor, or ``(B,)`` with ``reduction="none"``.

    Raises:
        TypeError: on a ``camera`` that is no camera, or inputs (the camera's
            parameters included) of different floating dtypes.
        ValueError: on a ``reduction`` or ``penalty`` not listed above, an ``eps``
            that is not finite and > 0 (with ``"charbonnier"``), keypoints that are
            not ``(B, K, 2)`` or ``(B, K, 3)``, a ``confidence`` given with
            ``(B, K, 3)`` keypoints, or inputs (the camera included) on different
            devices.
        ShapeError: on inputs whose shapes do not match.
        ValueCheckError: on non-finite camera parameters (a non-positive scale or
            focal length, a rotation that is not one), negative confidences,
            non-finite keypoints or points where the confidence is positive, or
            keypoints that count beyond :data:`NORMALIZED_KEYPOINT_BOUND` (keypoints
            in pixels; value checks, see :mod:`kornia_tpose.core.check`).

    Example:
        >>> import torch
        >>> pred = torch.zeros(1, 2, 2)
        >>> gt = torch.tensor([[[0.1, 0.0, 1.0], [0.5, 0.5, 0.0]]])  # the 2nd is missing
        >>> keypoint_loss(pred, gt, penalty="l1")
        tensor(0.1000)
    """
    check_reduction(reduction)
    _check_keypoints_odd(points, keypoints, confidence)
    xy, conf = split_keypoints(keypoints, confidence)
    check_floating(points, "points", xy.dtype)
    dims = {"B": xy.shape[0], "K": xy.shape[1]}
    if camera is not None:
        check_shape(points, ["B", "K", 3], "points (3D joints, with a camera)", dims)
        camera = as_camera(camera)
        check_camera_batch(camera, xy.shape[0], "keypoints")
        camera.check_values("camera")
    else:
        check_shape(points, ["B", "K", 2], "points (2D projections, without a camera)", dims)
    check_same_device({"points": points, "keypoints": keypoints})
    if camera is not None and camera.device != points.device:
        raise ValueError(f"camera: expected parameters on {points.device} (the device of "
                         f"points and keypoints), got them on {camera.device}")
    conf = conf.detach()
    # Value checks: confidences finite and >= 0; the keypoints and points that count
    # (confidence > 0) finite. A missing keypoint (confidence 0) may hold anything.
    check_range(conf, "confidence" if confidence is not None else "keypoints[..., 2] "
                "(the confidence)", 0.0, None)
    seen = conf > 0
    what = "where the confidence is > 0"
    check_finite(xy, "keypoints", seen[..., None], what)
    check_finite(points, "points", seen[..., None], what)
    check_normalized_keypoints(xy, seen)
    if camera is not None:
        points = _finite_points(points)
    projected = points if camera is None else camera.project(points)
    # Selected, not multiplied: what a missing keypoint holds reaches neither the
    # value nor the gradient.
    residual = torch.where(seen[..., None], projected - xy, 0.0)
    per_keypoint = apply_penalty(residual, penalty, eps).sum(-1)
    return reduce_loss(conf * per_keypoint, reduction, weight=conf)


def check_normalized_keypoints(keypoints: torch.Tensor, seen: torch.Tensor,
                               name: str = "keypoints") -> None:
    """A value check: keypoints that count lie within :data:`NORMALIZED_KEYPOINT_BOUND`.

    Args:
        keypoints: ``(..., 2)`` keypoints in normalised image coordinates.
        seen: ``(...)`` bool, the keypoints that count (confidence > 0); the others
            may hold anything.
        name: the argument's name in the message.

    Raises:
        ValueCheckError: naming ``name``, on a keypoint that counts with ``|x|`` or
            ``|y|`` above the bound (keypoints in pixels), with the hint to convert
            them with :func:`~kornia_tpose.geometry.camera.pixels_to_normalized`.
            Skipped when the value checks are off (see :mod:`kornia_tpose.core.check`).
    """
    xy = keypoints
    if not value_checks_enabled() or xy.is_meta or xy.numel() == 0:
        return
    largest = float(torch.where(seen[..., None], xy.detach().abs(), 0.0).amax())
    if largest <= NORMALIZED_KEYPOINT_BOUND:
        return
    bad = seen[..., None] & (xy.detach().abs() > NORMALIZED_KEYPOINT_BOUND)
    first = tuple(int(i) for i in bad.nonzero()[0])
    raise ValueCheckError(
        f"{name}: expected normalised image coordinates (-1 and +1 the image edges, "
        f"|x|, |y| <= {NORMALIZED_KEYPOINT_BOUND} where the confidence is > 0), got "
        f"{int(bad.sum())} values beyond (the largest {largest:g}, the first at index "
        f"{first}): keypoints in pixels of an image (H, W) convert with "
        f"pixels_to_normalized(keypoints, (H, W))"
    )


def _check_keypoints_odd(points: object, keypoints: object, confidence: object) -> None:
    """Blame ``keypoints`` when their dtype or device alone differs from the others'.

    :func:`split_keypoints` checks ``confidence`` against ``keypoints`` first, which
    would name ``confidence`` when only ``keypoints`` are of another dtype or device
    than ``points`` and ``confidence``; the other mismatches are left to the checks
    that follow.
    """
    if not all(isinstance(x, torch.Tensor) and x.is_floating_point()
               for x in (points, keypoints, confidence)):
        return
    if points.dtype == confidence.dtype != keypoints.dtype:
        raise TypeError(f"keypoints: expected dtype {points.dtype} (that of points and "
                        f"confidence), got {keypoints.dtype}")
    if points.device == confidence.device != keypoints.device:
        raise ValueError(f"keypoints: expected a tensor on {points.device} (the device of "
                         f"points and confidence), got one on {keypoints.device}")


def _finite_points(points: torch.Tensor) -> torch.Tensor:
    """``points`` with every non-finite point (all missing ones) moved to a finite one.

    A NaN point projected by the camera would make the camera's gradient NaN even
    though its residual is masked (the projection's backward multiplies the zero
    gradient by NaN). Such points go to the mean of their sample's finite points
    (0 when there is none), which lies in front of any camera that sees the body.
    """
    finite = torch.isfinite(points).all(-1, keepdim=True)
    weight = finite.to(points.dtype)
    safe = torch.where(finite, points, 0.0).detach()
    centre = (safe * weight).sum(1, keepdim=True) / weight.sum(1, keepdim=True).clamp_min(1)
    return torch.where(finite, points, centre)


class KeypointLoss(nn.Module):
    """Module form of :func:`keypoint_loss`; stores only its options.

    Args:
        penalty: ``"l2"`` (squared, default), ``"l1"`` or ``"charbonnier"``.
        eps: the Charbonnier width (normalised units).
        reduction: ``"mean"`` (default) or ``"none"``.

    Raises:
        ValueError: when ``penalty`` or ``reduction`` is not one of these, or ``eps``
            is not finite and > 0 with ``"charbonnier"``.
    """

    def __init__(self, *, penalty: Penalty = "l2", eps: float = 1e-3,
                 reduction: Reduction = "mean") -> None:
        super().__init__()
        check_penalty(penalty, eps)
        check_reduction(reduction)
        self.penalty = penalty
        self.eps = eps
        self.reduction = reduction

    def extra_repr(self) -> str:
        """The settings shown by ``print(module)``."""
        return settings_repr(penalty=self.penalty, eps=self.eps, reduction=self.reduction)

    def forward(
        self,
        points: torch.Tensor,
        keypoints: torch.Tensor,
        confidence: torch.Tensor | None = None,
        camera: CameraLike | None = None,
    ) -> torch.Tensor:
        """See :func:`keypoint_loss`.

        Args:
            points: ``(B, K, 3)`` joints (with ``camera``) or ``(B, K, 2)`` projections.
            keypoints: ``(B, K, 2)``, or ``(B, K, 3)`` with the confidence last.
            confidence: ``(B, K)`` non-negative confidences, or ``None``.
            camera: the cameras of the frames (batch ``B``), or ``None``.

        Raises:
            TypeError: on a ``camera`` that is no camera, or inputs of different
                floating dtypes.
            ValueError: on keypoints that are not ``(B, K, 2)`` or ``(B, K, 3)``, a
                ``confidence`` given with ``(B, K, 3)`` keypoints, or inputs on
                different devices.
            ShapeError: on inputs whose shapes do not match.
            ValueCheckError: on non-finite or invalid camera parameters, negative
                confidences, non-finite keypoints or points where the confidence is
                positive, or keypoints in pixels (value checks, see
                :func:`keypoint_loss`).
        """
        return keypoint_loss(
            points, keypoints, confidence, camera=camera, penalty=self.penalty, eps=self.eps,
            reduction=self.reduction,
        )
