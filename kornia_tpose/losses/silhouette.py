"""The silhouette term: the projected body must lie inside the person mask and cover it.

Texture consistency compares only the texels that two frames both see, so a pose that
hides a wrong limb (behind the body, or outside the person mask, which makes its texels
invisible) drops that limb out of the comparison: the term can be lowered by hiding
mistakes instead of correcting them (``docs/demo.rst``, "texture consistency rewards
hiding"). The silhouette term closes that escape with a signal that does not depend on
visibility: every projected vertex must fall inside the person mask, and every pixel of
the mask's boundary must have a projected vertex near it (a one-sided chamfer each way,
between the projected vertices and the boundary pixels of the mask).

Both parts are cheap and differentiable in the projected points: the nearest boundary
pixel of each point and the nearest point of each boundary pixel are searched without
gradient (in chunks, a few megabytes at a time), then the distances to them are
recomputed with gradient; the gradient equals that of the minimum.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from kornia_tpose.core.check import (
    ShapeError,
    check_finite,
    check_floating,
    check_nonnegative,
    check_same_device,
    check_shape,
)
from kornia_tpose.core.display import dataclass_repr, settings_repr
from kornia_tpose.losses.penalties import Penalty, check_penalty
from kornia_tpose.losses.reduction import Reduction, check_reduction, reduce_loss

__all__ = [
    "SilhouetteLoss",
    "SilhouetteTarget",
    "mask_boundary",
    "silhouette_loss",
    "silhouette_loss_naive",
    "strided_vertex_ids",
]

#: Elements of one chunk of the nearest-neighbour search (points x boundary pixels): on
#: the CPU a cache's worth; on other devices, where each chunk costs kernel launches,
#: 256 MB of float32 distances (a batch of 64 images of 6890 points and 1000 boundary
#: pixels in 7 chunks).
_CHUNK_ELEMENTS = 1 << 18
_DEVICE_CHUNK_ELEMENTS = 1 << 26


def mask_boundary(mask: torch.Tensor) -> torch.Tensor:
    """``(B, H, W)`` bool: the mask pixels with a 4-neighbour outside the mask.

    That is the mask less its erosion by a 3 x 3 cross with a zero border: kornia's
    ``morphology.erosion`` with ``border_type="constant", border_value=0`` gives the
    same (its default geodesic border does not), 15-26 times slower at 64 x 224 x 224
    on one CPU thread (AMD EPYC): four shifted views here.

    Pixels beyond the image count as outside, so mask pixels on the image's edge are
    boundary pixels. The mask pixel nearest to any pixel outside the mask is always a
    boundary pixel (a nearer neighbour towards it would exist otherwise), which is what
    makes the boundary enough for the distances of :func:`silhouette_loss`.

    Args:
        mask: ``(B, H, W)`` masks, bool or numbers (non-zero inside).

    Raises:
        TypeError: on a ``mask`` that is not a tensor.
        ShapeError: on a mask that is not ``(B, H, W)``.
    """
    check_shape(mask, ["B", "H", "W"], "mask")
    inside = mask.bool()
    padded = nn.functional.pad(inside[:, None].to(torch.uint8), (1, 1, 1, 1))[:, 0].bool()
    interior = (padded[:, :-2, 1:-1] & padded[:, 2:, 1:-1]
                & padded[:, 1:-1, :-2] & padded[:, 1:-1, 2:])
    return inside & ~interior


@dataclass(frozen=True)
class SilhouetteTarget:
    """What :func:`silhouette_loss` compares projected points with, built once per mask.

    Attributes:
        mask: ``(B, H, W)`` bool person masks.
        boundary: ``(B, K, 2)`` the boundary pixels' centres (:func:`mask_boundary`) in
            normalised image coordinates (``-1``/``+1`` the image edges, the
            convention of keypoints and of
            :meth:`~kornia_tpose.geometry.camera.WeakPerspectiveCamera.project`),
            padded to the longest boundary of the batch.
        boundary_weight: ``(B, K)`` 1 on boundary pixels, 0 on the padding and on every
            pixel of an image without a mask (``present`` false).
        present: ``(B,)`` bool: the images that have a mask; the others contribute
            nothing.

    Example:
        >>> import torch
        >>> mask = torch.zeros(1, 1, 4, 4)
        >>> mask[..., 1:3, 1:3] = 1
        >>> SilhouetteTarget.from_masks(mask).boundary.shape  # a 2 x 2 square: 4 pixels
        torch.Size([1, 4, 2])
    """

    __repr__ = dataclass_repr

    mask: torch.Tensor
    boundary: torch.Tensor
    boundary_weight: torch.Tensor
    present: torch.Tensor

    @classmethod
    def from_masks(cls, masks: torch.Tensor, present: torch.Tensor | None = None,
                   dtype: torch.dtype = torch.float64) -> SilhouetteTarget:
        """The target of ``masks``: ``(B, 1, H, W)`` (or ``(B, H, W)``), ``> 0.5`` inside.

        Args:
            masks: the person masks, float in ``[0, 1]`` or bool.
            present: optional ``(B,)`` bool, the images whose mask is known (all when
                ``None``).
            dtype: the floating dtype of the boundary coordinates (float64 by
                default: the loss rounds them once to the points' dtype).

        Raises:
            ShapeError: on masks that are not ``(B, 1, H, W)`` or ``(B, H, W)`` (or have
                no pixels), or a ``present`` of another batch size.
            TypeError: on ``masks`` that are not a tensor, or a ``dtype`` that is not
                floating point.
            ValueError: on a ``present`` on another device than ``masks``.
            ValueCheckError: on non-finite mask values.
        """
        if not isinstance(masks, torch.Tensor):
            raise TypeError(f"masks: expected a tensor, got {type(masks).__name__}")
        if not dtype.is_floating_point:
            raise TypeError(f"dtype: expected a floating-point dtype, got {dtype}")
        given = tuple(masks.shape)
        if masks.ndim == 4:
            dims = check_shape(masks, ["B", 1, "H", "W"], "masks")
            masks = masks[:, 0]
        else:
            dims = check_shape(masks, ["B", "H", "W"], "masks")
        if not (dims["H"] and dims["W"]):
            raise ShapeError(
                f"masks: expected images of at least 1 x 1 pixels, got {given}"
            )
        if masks.is_floating_point():
            check_finite(masks, "masks")
            inside = masks > 0.5
        else:
            inside = masks.bool()
        batch, height, width = inside.shape
        if present is None:
            present = torch.ones(batch, dtype=torch.bool, device=inside.device)
        else:
            check_shape(present, ["B"], "present", dims)
            check_same_device({"masks": masks, "present": present})
            present = present.bool()
        edge = mask_boundary(inside) & present[:, None, None]
        counts = edge.flatten(1).sum(1)
        size = max(int(counts.max()), 1) if batch else 1
        boundary = torch.zeros(batch, size, 2, dtype=dtype, device=inside.device)
        weight = torch.zeros(batch, size, dtype=dtype, device=inside.device)
        image, row, col = torch.nonzero(edge, as_tuple=True)  # row-major per image
        start = torch.cumsum(counts, 0) - counts
        slot = torch.arange(image.numel(), device=inside.device) - start[image]
        boundary[image, slot, 0] = (col.to(dtype) + 0.5) * (2.0 / width) - 1.0
        boundary[image, slot, 1] = (row.to(dtype) + 0.5) * (2.0 / height) - 1.0
        weight[image, slot] = 1.0
        return cls(inside, boundary, weight, present)

    def __len__(self) -> int:
        return self.mask.shape[0]

    def to(self, device: torch.device | str | None = None,
           dtype: torch.dtype | None = None) -> SilhouetteTarget:
        """The same target on ``device``, its coordinates in ``dtype``.

        Args:
            device: the device of every tensor; unchanged when ``None``.
            dtype: the floating dtype of ``boundary`` and ``boundary_weight``;
                unchanged when ``None``.
        """
        return SilhouetteTarget(self.mask.to(device), self.boundary.to(device, dtype),
                                self.boundary_weight.to(device, dtype), self.present.to(device))


def strided_vertex_ids(num_vertices: int, count: int,
                       device: torch.device | str | None = None) -> torch.Tensor:
    """Indices of about ``count`` of ``num_vertices`` vertices, evenly strided by index.

    The silhouette term's cost grows with the points times the boundary pixels; a mesh's
    vertices are far denser than the pixels of a small image, so every ``k``-th one
    (``k = ceil(num_vertices / count)``) outlines it as well. All of them when ``count``
    is 0 or at least ``num_vertices``.

    Args:
        num_vertices: the number of vertices, an integer >= 0.
        count: about how many indices to keep, an integer >= 0 (0 keeps all).
        device: the device of the result.

    Returns:
        ``(M,)`` ``int64`` vertex indices, increasing.

    Raises:
        ValueError: when ``num_vertices`` or ``count`` is not an integer >= 0.

    Example:
        >>> strided_vertex_ids(10, 4)
        tensor([0, 3, 6, 9])
    """
    num_vertices = check_nonnegative(num_vertices, "num_vertices", "an integer >= 0",
                                     integer=True)
    count = check_nonnegative(count, "count", "an integer >= 0", integer=True)
    stride = 1 if count == 0 or count >= num_vertices else -(-num_vertices // count)
    return torch.arange(0, num_vertices, stride, device=device)


def _check_inputs(points: torch.Tensor, target: SilhouetteTarget, penalty: str,
                  eps: float, margin: float) -> dict[str, int]:
    if not isinstance(target, SilhouetteTarget):
        raise TypeError(f"target: expected a SilhouetteTarget, got {type(target).__name__}")
    check_floating(points, "points")
    dims = check_shape(points, ["B", "N", 2], "points")
    if dims["N"] == 0:
        raise ShapeError(
            "points: expected at least one point per image (the coverage half measures "
            f"each boundary pixel's distance to its nearest point), got {tuple(points.shape)}"
        )
    check_shape(target.mask, ["B", "H", "W"], "target.mask", dims)
    check_same_device({"points": points, "target.mask": target.mask,
                       "target.boundary": target.boundary})
    check_penalty(penalty, eps)
    _check_margin(margin)
    check_finite(points, "points")
    return dims


def _check_margin(margin: object) -> None:
    check_nonnegative(margin, "margin", "a finite distance >= 0 (pixels)")


def _penalise(squared: torch.Tensor, penalty: str, eps: float) -> torch.Tensor:
    """The penalty of a distance, from its square (safe gradient at distance 0)."""
    if penalty == "l2":
        return squared
    if penalty == "charbonnier":
        return torch.sqrt(squared + eps * eps) - eps
    positive = squared > 0
    return torch.where(positive, torch.sqrt(torch.where(positive, squared, 1.0)), 0.0)


def _beyond(squared: torch.Tensor, margin: float) -> torch.Tensor:
    """``max(0, d - margin)^2`` from ``d^2`` (the gradient safe where it is 0)."""
    if margin == 0:
        return squared
    far = squared > margin * margin
    distance = torch.sqrt(torch.where(far, squared, 1.0))
    return torch.where(far, (distance - margin).square(), 0.0)


def _inside(points: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Whether each point's pixel is in the mask, and whether it is in the image."""
    height, width = mask.shape[-2:]
    col = torch.floor((points[..., 0] + 1) * (width / 2))
    row = torch.floor((points[..., 1] + 1) * (height / 2))
    in_image = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    index = (row.clamp(0, height - 1) * width + col.clamp(0, width - 1)).long()
    inside = torch.gather(mask.flatten(1), 1, index) & in_image
    return inside, in_image


@torch.no_grad()
def _nearest(points: torch.Tensor, boundary: torch.Tensor, weight: torch.Tensor
             ) -> tuple[torch.Tensor, torch.Tensor]:
    """Each point's nearest boundary pixel ``(B, N)``, each boundary pixel's nearest point.

    The second is ``(B, K)``. The squared distances are ``|b|^2 - 2 b.p + |p|^2``, one
    batched product of augmented coordinates laid out ``(images, K, points)``, so that
    both searches are reductions along memory; a few images (or a part of one image's
    points) at a time, to stay in cache on the CPU (and in far larger chunks on other
    devices, where each costs launches). Only the choice of the nearest comes from
    here: the distances themselves are recomputed exactly by the caller.
    """
    batch, count = points.shape[:2]
    pixels = boundary.shape[1]
    # the padding sits far away: never anyone's nearest
    far = torch.where(weight[..., None] > 0, boundary, 1e4)
    left = torch.cat([-2 * far, torch.ones_like(far[..., :1]),
                      far.square().sum(-1, keepdim=True)], -1)  # (B, K, 4)
    right = torch.cat([points, points.square().sum(-1, keepdim=True),
                       torch.ones_like(points[..., :1])], -1).transpose(1, 2)  # (B, 4, N)
    elements = _CHUNK_ELEMENTS if points.device.type == "cpu" else _DEVICE_CHUNK_ELEMENTS
    images = max(1, elements // max(pixels * count, 1))
    span = max(1, elements // max(images * pixels, 1))
    to_boundary = torch.zeros(batch, count, dtype=torch.long, device=points.device)
    to_point = torch.zeros(batch, pixels, dtype=torch.long, device=points.device)
    for first in range(0, batch, images):
        rows = slice(first, first + images)
        best = None
        for begin in range(0, count, span):
            squared = torch.bmm(left[rows], right[rows, :, begin:begin + span])  # (b, K, n)
            to_boundary[rows, begin:begin + span] = squared.argmin(1)
            value, index = squared.min(2)  # (b, K)
            if best is None:
                best, to_point[rows] = value, index
            else:  # the earliest of equals, as one search over all points would keep
                better = value < best
                best = torch.where(better, value, best)
                to_point[rows] = torch.where(better, index + begin, to_point[rows])
    return to_boundary, to_point


def silhouette_loss(
    points: torch.Tensor,
    target: SilhouetteTarget,
    *,
    penalty: Penalty = "l2",
    eps: float = 1e-2,
    margin: float = 0.5**0.5,
    reduction: Reduction = "mean",
) -> torch.Tensor:
    r"""How far the projected points leave the person mask, plus how far they leave it uncovered.

    With the projected points ``p_n`` of an image (normalised image coordinates), its
    mask ``M`` and the centres ``b_k`` of the mask's boundary pixels
    (:func:`mask_boundary`), both in normalised coordinates,

    .. math::

        L = \frac{1}{N} \sum_n [p_n \notin M]\, \rho\big(\max(0, \min_k \|p_n - b_k\| - m)\big)
          + \frac{1}{K} \sum_k \rho\big(\min_n \|b_k - p_n\|\big):

    the first part pulls every point that falls outside the mask towards it (its
    distance to the nearest mask pixel centre, less the margin ``m``: by default half
    a pixel's diagonal, so that a point on the square of a mask pixel costs nothing
    and the exact silhouette, whose outline runs up to that far from the centres of
    the pixels it covers, is not pulled inwards), the second pulls points towards every
    boundary pixel that none is near, so that the body can neither leave the mask nor
    shrink inside it. A point is inside when the pixel it falls in is in the mask;
    points beyond the image cost nothing in the first part (the mask says nothing
    there). ``rho`` is the squared distance (``"l2"``, the scale of the keypoint term),
    the distance (``"l1"``) or Charbonnier's ``sqrt(d^2 + eps^2) - eps``. The mask and
    the boundary are data (no gradient); the gradient reaches the points.

    Pass all the vertices of the posed mesh (their projection's outline is the
    silhouette), projected with the predicted camera, e.g.
    ``camera.project(output.vertices)``.

    Args:
        points: ``(B, N, 2)`` projected points in normalised image coordinates.
        target: the images' :class:`SilhouetteTarget` (``SilhouetteTarget.from_masks``).
        penalty: ``"l2"``, ``"l1"`` or ``"charbonnier"``, of the distances.
        eps: the Charbonnier width, in normalised units.
        margin: the distance a point may lie outside the mask pixels' centres at no
            cost, in pixels (of the image's shorter side), ``>= 0``.
        reduction: ``"mean"``: the mean over the images with a mask (``0`` with a zero
            gradient when none has one); ``"none"``: ``(B,)`` per image (``0`` for the
            images without one). An empty mask counts as none: there is no pixel to
            pull the points towards.

    Returns:
        A scalar, or ``(B,)`` with ``reduction="none"``.

    Raises:
        TypeError: on a target that is not a :class:`SilhouetteTarget`, or
            ``points`` that are not a floating-point tensor.
        ShapeError: on ``points`` that are not ``(B, N, 2)`` with ``B`` the target's
            images, or no points.
        ValueError: on a ``reduction`` or ``penalty`` not listed above, an ``eps`` that
            is not finite and > 0 with ``"charbonnier"``, a ``margin`` that is not a
            finite number >= 0, or ``points`` on another device than the target.
        ValueCheckError: on non-finite points.

    Example:
        >>> import torch
        >>> mask = torch.zeros(1, 1, 8, 8)
        >>> mask[..., 2:6, 2:6] = 1  # a square of half the image's width
        >>> target = SilhouetteTarget.from_masks(mask)
        >>> corners = torch.tensor([[[-0.5, -0.5], [0.5, -0.5], [-0.5, 0.5], [0.5, 0.5]]])
        >>> # inside; the 8 boundary pixels between the corners are 0.25 from one
        >>> round(float(silhouette_loss(corners * 0.75, target)), 4)  # 8 * 0.25^2 / 12
        0.0417
        >>> float(silhouette_loss(corners * 3.0, target)) > 1.0  # outside the mask
        True
    """
    check_reduction(reduction)
    _check_inputs(points, target, penalty, eps, margin)
    boundary = target.boundary.to(points.dtype)
    weight = target.boundary_weight.to(points.dtype)
    to_boundary, to_point = _nearest(points.detach(), boundary, weight)
    inside, in_image = _inside(points.detach(), target.mask)
    outside = (~inside & in_image & target.present[:, None]).to(points.dtype)
    nearest_boundary = torch.gather(boundary, 1, to_boundary[..., None].expand(-1, -1, 2))
    pixel = 2.0 / min(target.mask.shape[-2:])
    beyond = _beyond((points - nearest_boundary).square().sum(-1), margin * pixel)
    away = _penalise(beyond, penalty, eps)
    has_boundary = weight.sum(1) > 0
    away = torch.where(outside > 0, away, 0.0) * has_boundary[:, None]
    nearest_point = torch.gather(points, 1, to_point[..., None].expand(-1, -1, 2))
    uncovered = _penalise((boundary - nearest_point).square().sum(-1), penalty, eps) * weight
    per_image = away.mean(1) + (
        uncovered.sum(1) / weight.sum(1).clamp_min(1.0))
    counted = (target.present & has_boundary).to(points.dtype)
    return reduce_loss(per_image * counted, reduction, weight=counted)


def silhouette_loss_naive(
    points: torch.Tensor,
    masks: torch.Tensor,
    *,
    penalty: Penalty = "l2",
    eps: float = 1e-2,
    margin: float = 0.5**0.5,
) -> torch.Tensor:
    """Slow reference for :func:`silhouette_loss` (``reduction="mean"``, every mask present).

    Loops over the images, the points and the mask pixels in Python on the masks
    themselves (no :class:`SilhouetteTarget`): a point's pixel is looked up directly,
    its distance is the minimum over **all** mask pixels (not only the boundary), and
    the boundary is found pixel by pixel. The inputs are not checked.

    Args:
        points: ``(B, N, 2)`` projected points in normalised image coordinates.
        masks: ``(B, 1, H, W)`` or ``(B, H, W)`` masks, ``> 0.5`` inside.
        penalty: ``"l2"``, ``"l1"`` or ``"charbonnier"``, of the distances.
        eps: the Charbonnier width, in normalised units.
        margin: the free distance outside the mask pixels' centres, in pixels.

    Returns:
        A scalar, the mean over the images with a non-empty mask.
    """
    masks = masks[:, 0] if masks.ndim == 4 else masks
    total, images = points.new_zeros(()), 0
    for b in range(points.shape[0]):
        mask = masks[b] > 0.5
        height, width = mask.shape
        centres, edge = [], []
        for row in range(height):
            for col in range(width):
                if not bool(mask[row, col]):
                    continue
                centre = torch.tensor([(col + 0.5) * 2 / width - 1, (row + 0.5) * 2 / height - 1],
                                      dtype=points.dtype, device=points.device)
                centres.append(centre)
                neighbours = ((row - 1, col), (row + 1, col), (row, col - 1), (row, col + 1))
                if any(not (0 <= r < height and 0 <= c < width) or not bool(mask[r, c])
                       for r, c in neighbours):
                    edge.append(centre)
        if not edge:
            continue
        images += 1

        def rho(squared: torch.Tensor) -> torch.Tensor:
            if penalty == "l2":
                return squared
            if penalty == "charbonnier":
                return torch.sqrt(squared + eps * eps) - eps
            return torch.sqrt(squared) if float(squared.detach()) > 0 else squared * 0.0

        away = points.new_zeros(())
        for p in points[b]:
            col = int(torch.floor((p[0].detach() + 1) * width / 2))
            row = int(torch.floor((p[1].detach() + 1) * height / 2))
            if not (0 <= row < height and 0 <= col < width) or bool(mask[row, col]):
                continue
            squared = torch.stack([(p - c).square().sum() for c in centres])
            distance = squared[int(squared.detach().argmin())]
            beyond = torch.sqrt(distance) - margin * 2 / min(height, width)
            if float(beyond.detach()) > 0:
                away = away + rho(beyond.square())
        uncovered = points.new_zeros(())
        for c in edge:
            squared = (points[b] - c).square().sum(-1)
            uncovered = uncovered + rho(squared[int(squared.detach().argmin())])
        total = total + away / max(points.shape[1], 1) + uncovered / len(edge)
    return total / max(images, 1)


class SilhouetteLoss(nn.Module):
    """Module form of :func:`silhouette_loss`; stores only its options.

    Args:
        penalty: ``"l2"`` (default), ``"l1"`` or ``"charbonnier"``, of the distances.
        eps: the Charbonnier width, in normalised units.
        margin: the distance a point may lie outside the mask pixels' centres at no
            cost, in pixels, ``>= 0``.
        reduction: ``"mean"`` (default) or ``"none"``.

    Raises:
        ValueError: when ``penalty`` or ``reduction`` is not one of these, ``eps`` is
            not finite and > 0 with ``"charbonnier"``, or ``margin`` is not a finite
            number >= 0.

    Example:
        >>> import torch
        >>> target = SilhouetteTarget.from_masks(torch.ones(2, 1, 8, 8))
        >>> SilhouetteLoss()(torch.rand(2, 50, 2) * 2 - 1, target).shape
        torch.Size([])
    """

    def __init__(self, *, penalty: Penalty = "l2", eps: float = 1e-2,
                 margin: float = 0.5**0.5, reduction: Reduction = "mean") -> None:
        super().__init__()
        check_penalty(penalty, eps)
        check_reduction(reduction)
        _check_margin(margin)
        self.penalty, self.eps, self.margin, self.reduction = penalty, eps, margin, reduction

    def extra_repr(self) -> str:
        """The settings shown by ``print(module)``."""
        return settings_repr(penalty=self.penalty, eps=self.eps, margin=self.margin,
                             reduction=self.reduction)

    def forward(self, points: torch.Tensor, target: SilhouetteTarget) -> torch.Tensor:
        """See :func:`silhouette_loss`.

        Args:
            points: ``(B, N, 2)`` projected points in normalised image coordinates.
            target: the images' :class:`SilhouetteTarget`.

        Raises:
            TypeError: on a target that is not a :class:`SilhouetteTarget`, or
                ``points`` that are not a floating-point tensor.
            ShapeError: on ``points`` that are not ``(B, N, 2)`` with ``B`` the
                target's images, or no points.
            ValueError: on ``points`` on another device than the target.
            ValueCheckError: on non-finite points.
        """
        return silhouette_loss(points, target, penalty=self.penalty, eps=self.eps,
                               margin=self.margin, reduction=self.reduction)
