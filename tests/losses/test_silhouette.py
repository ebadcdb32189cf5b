"""The silhouette term against OpenCV's morphology and distance transform and a slow loop."""

import re

import cv2
import numpy as np
import pytest
import torch

from kornia_tpose.core.check import ShapeError, ValueCheckError
from kornia_tpose.losses import (
    LossInputs,
    SilhouetteLoss,
    SilhouetteTarget,
    TexturePoseLoss,
    mask_boundary,
    silhouette_loss,
    silhouette_loss_naive,
)
from kornia_tpose.losses import silhouette as silhouette_module


def _random_masks(batch, height, width, seed):
    """Blobby masks: thresholded smoothed noise (several parts, holes, edge contact)."""
    g = torch.Generator().manual_seed(seed)
    noise = torch.rand(batch, 1, height // 3 + 1, width // 3 + 1, generator=g)
    smooth = torch.nn.functional.interpolate(noise, size=(height, width), mode="bilinear")
    return (smooth > 0.55).to(torch.float32)


def _centres(rows, cols, height, width):
    """Normalised coordinates of pixel centres (x from the column, y from the row)."""
    return torch.stack([(cols + 0.5) * (2 / width) - 1, (rows + 0.5) * (2 / height) - 1], -1)


def test_boundary_is_mask_minus_its_cross_erosion_as_opencv_computes_it():
    masks = _random_masks(3, 17, 23, seed=1)
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    for mask, edge in zip(masks[:, 0], mask_boundary(masks[:, 0])):
        m = mask.numpy().astype(np.uint8)
        eroded = cv2.erode(m, cross, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        np.testing.assert_array_equal(edge.numpy(), (m - eroded).astype(bool))


def test_boundary_is_mask_minus_kornias_cross_erosion():
    import kornia

    masks = _random_masks(3, 15, 21, seed=15)
    cross = torch.tensor([[0.0, 1.0, 0.0], [1.0, 1.0, 1.0], [0.0, 1.0, 0.0]])
    eroded = kornia.morphology.erosion(masks, cross, border_type="constant", border_value=0.0)
    assert torch.equal(mask_boundary(masks[:, 0]), masks[:, 0].bool() & ~eroded[:, 0].bool())


def test_target_lists_every_boundary_pixel_once_in_normalised_coordinates():
    masks = _random_masks(2, 9, 14, seed=2)
    masks[1] = 0  # no mask pixel at all: no boundary, all padding
    target = SilhouetteTarget.from_masks(masks)
    rows, cols = torch.nonzero(mask_boundary(masks[:, 0])[0], as_tuple=True)
    expected = _centres(rows.double(), cols.double(), 9, 14)
    count = len(rows)
    assert int(target.boundary_weight[0].sum()) == count
    torch.testing.assert_close(target.boundary[0, :count], expected)
    assert float(target.boundary_weight[1].sum()) == 0.0
    assert target.present.tolist() == [True, True]


def test_outside_distance_is_opencv_exact_distance_transform():
    """One point on each outside pixel's centre, the boundary covered exactly: the loss is
    that point's squared distance to the nearest mask pixel centre (margin 0)."""
    height = width = 16
    mask = _random_masks(1, height, width, seed=3)
    outside = (1 - mask[0, 0]).numpy().astype(np.uint8)
    distance = cv2.distanceTransform(outside, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    target = SilhouetteTarget.from_masks(mask)
    edge = target.boundary[0, target.boundary_weight[0] > 0]
    rows, cols = np.nonzero(outside)
    for row, col in list(zip(rows, cols))[::7]:
        point = _centres(torch.tensor([row]).double(), torch.tensor([col]).double(),
                         height, width)
        points = torch.cat([edge, point])[None]
        loss = silhouette_loss(points, target, margin=0.0)
        expected = (distance[row, col] * 2 / width) ** 2 / points.shape[1]
        assert float(loss) == pytest.approx(expected, rel=1e-5)


def test_zero_when_the_points_are_the_mask_pixels():
    masks = _random_masks(2, 12, 12, seed=4)
    points = []
    for mask in masks[:, 0]:
        rows, cols = torch.nonzero(mask, as_tuple=True)
        points.append(_centres(rows.double(), cols.double(), 12, 12)[:40])
    size = min(len(p) for p in points)
    points = torch.stack([p[:size] for p in points])
    target = SilhouetteTarget.from_masks(masks)
    # the boundary's padding slots hold the first boundary pixel again (still inside)
    edge = torch.where(target.boundary_weight[..., None] > 0, target.boundary,
                       target.boundary[:, :1])
    assert float(silhouette_loss(torch.cat([points, edge], 1), target)) == 0.0


@pytest.mark.parametrize("penalty", ["l2", "l1", "charbonnier"])
@pytest.mark.parametrize("margin", [0.0, 0.5**0.5, 2.5])
@pytest.mark.parametrize("size", [(10, 10), (8, 13)])
def test_matches_slow_loop_values_and_gradients(penalty, margin, size):
    masks = _random_masks(3, *size, seed=5)
    masks[2] = 0
    masks[2, 0, 3:5, 2:6] = 1  # one small rectangle
    g = torch.Generator().manual_seed(6)
    points = (torch.rand(3, 25, 2, generator=g, dtype=torch.float64) * 2.6 - 1.3)
    points.requires_grad_(True)
    loss = silhouette_loss(points, SilhouetteTarget.from_masks(masks), penalty=penalty,
                           eps=0.05, margin=margin)
    expected = silhouette_loss_naive(points, masks, penalty=penalty, eps=0.05, margin=margin)
    torch.testing.assert_close(loss, expected, rtol=1e-12, atol=1e-14)
    grad, = torch.autograd.grad(loss, points)
    grad_expected, = torch.autograd.grad(expected, points)
    torch.testing.assert_close(grad, grad_expected, rtol=1e-10, atol=1e-14)


def test_float32_agrees_with_float64(device):
    masks = _random_masks(4, 32, 32, seed=7)
    g = torch.Generator().manual_seed(8)
    points = torch.rand(4, 300, 2, generator=g, dtype=torch.float64) * 2 - 1
    target = SilhouetteTarget.from_masks(masks)
    exact = silhouette_loss(points, target)
    single = silhouette_loss(points.float().to(device), target.to(device))
    torch.testing.assert_close(single.cpu().double(), exact, rtol=1e-4, atol=1e-7)


def test_chunked_search_gives_the_same_loss(monkeypatch):
    masks = _random_masks(2, 20, 20, seed=9)
    points = torch.rand(2, 500, 2, generator=torch.Generator().manual_seed(10),
                        dtype=torch.float64) * 2 - 1
    points.requires_grad_(True)
    target = SilhouetteTarget.from_masks(masks)
    whole = silhouette_loss(points, target)
    grad_whole, = torch.autograd.grad(whole, points)
    monkeypatch.setattr(silhouette_module, "_CHUNK_ELEMENTS", 97)  # many small chunks
    chunked = silhouette_loss(points, target)
    grad_chunked, = torch.autograd.grad(chunked, points)
    assert torch.equal(chunked.detach(), whole.detach())
    assert torch.equal(grad_chunked, grad_whole)


def test_search_launches_do_not_grow_with_the_batch_on_a_device():
    # On a device each chunk of the search costs launches: there one chunk holds many
    # images (the CPU's cache-sized chunks would hold a part of one image each here).
    from tests.simulated_device import SimulatedDevice

    g = torch.Generator().manual_seed(13)
    counts = []
    for batch in (2, 16):
        masks = _random_masks(batch, 48, 48, seed=14)
        points = torch.rand(batch, 3000, 2, generator=g, dtype=torch.float64) * 2 - 1
        target = SilhouetteTarget.from_masks(masks)
        assert target.boundary.shape[1] * 3000 > 2 * silhouette_module._CHUNK_ELEMENTS
        with SimulatedDevice() as sim:
            loss = silhouette_loss(points.to(sim.device), target.to(sim.device))
            counts.append((sum(sim.ops.values()), sim.synchronisations))
            loss = loss.cpu()
        assert torch.equal(loss, silhouette_loss(points, target))  # the CPU's value
    assert counts[1] == counts[0]


def test_gradcheck():
    masks = _random_masks(2, 10, 10, seed=11)
    points = torch.rand(2, 12, 2, generator=torch.Generator().manual_seed(12),
                        dtype=torch.float64) * 2.4 - 1.2
    points.requires_grad_(True)
    target = SilhouetteTarget.from_masks(masks)
    assert torch.autograd.gradcheck(
        lambda p: silhouette_loss(p, target, penalty="charbonnier", eps=0.1), (points,),
        eps=1e-7)


def test_outside_points_are_pulled_in_and_coverage_pulls_out():
    mask = torch.zeros(1, 1, 16, 16)
    mask[..., 4:12, 4:12] = 1
    target = SilhouetteTarget.from_masks(mask)
    far = torch.tensor([[[0.9, 0.0], [0.0, 0.0]]], requires_grad=True)  # right of the mask
    grad, = torch.autograd.grad(silhouette_loss(far, target), far)
    assert float(grad[0, 0, 0]) > 0  # descending moves it left, into the mask
    small = (torch.tensor([[[-0.1, -0.1], [0.1, 0.1]]])).requires_grad_(True)  # shrunk inside
    grad, = torch.autograd.grad(silhouette_loss(small, target), small)
    assert float(grad[0, 0, 0]) > 0 and float(grad[0, 1, 0]) < 0  # pulled apart


def test_points_beyond_the_image_cost_nothing_outside_and_masks_absent_count_nothing():
    mask = torch.ones(2, 1, 6, 6)
    target = SilhouetteTarget.from_masks(mask, present=torch.tensor([True, False]))
    edge = target.boundary[:1]
    beyond = torch.tensor([[[3.0, 0.0]]], dtype=torch.float64)
    points = torch.cat([edge, beyond], 1)
    assert float(silhouette_loss(points, SilhouetteTarget.from_masks(mask[:1]))) == 0.0
    per_image = silhouette_loss(torch.zeros(2, 3, 2, dtype=torch.float64), target,
                                reduction="none")
    assert float(per_image[1]) == 0.0 and float(per_image[0]) > 0.0
    mean = silhouette_loss(torch.zeros(2, 3, 2, dtype=torch.float64), target)
    assert float(mean) == float(per_image[0])  # the image without a mask is not counted


def test_no_mask_anywhere_gives_zero_with_zero_gradient():
    target = SilhouetteTarget.from_masks(torch.zeros(2, 1, 5, 5))
    points = torch.rand(2, 4, 2, requires_grad=True)
    loss = silhouette_loss(points, target)
    loss.backward()
    assert float(loss.detach()) == 0.0 and float(points.grad.abs().sum()) == 0.0


def test_bad_input_names_the_argument():
    target = SilhouetteTarget.from_masks(torch.ones(2, 1, 4, 4))
    with pytest.raises(TypeError, match="target: expected a SilhouetteTarget"):
        silhouette_loss(torch.zeros(2, 3, 2), torch.ones(2, 1, 4, 4))
    with pytest.raises(ShapeError, match="points"):
        silhouette_loss(torch.zeros(2, 3, 3), target)
    with pytest.raises(ShapeError, match="target.mask"):
        silhouette_loss(torch.zeros(3, 3, 2), target)
    with pytest.raises(ValueCheckError, match="points"):
        silhouette_loss(torch.full((2, 3, 2), float("nan")), target)
    with pytest.raises(ValueError, match="margin"):
        silhouette_loss(torch.zeros(2, 3, 2), target, margin=-1.0)
    with pytest.raises(ValueError, match="penalty"):
        silhouette_loss(torch.zeros(2, 3, 2), target, penalty="huber")
    with pytest.raises(ShapeError, match="masks"):
        SilhouetteTarget.from_masks(torch.ones(2, 3, 4, 4))
    with pytest.raises(ShapeError, match="present"):
        SilhouetteTarget.from_masks(torch.ones(2, 1, 4, 4), present=torch.ones(3, dtype=bool))
    with pytest.raises(ValueCheckError, match="masks"):
        SilhouetteTarget.from_masks(torch.full((1, 1, 4, 4), float("nan")))
    with pytest.raises(ShapeError, match="mask"):
        mask_boundary(torch.ones(1, 1, 4, 4))
    with pytest.raises(ShapeError, match=re.escape(
            "points: expected at least one point per image (the coverage half measures "
            "each boundary pixel's distance to its nearest point), got (2, 0, 2)")):
        silhouette_loss(torch.zeros(2, 0, 2), target)
    with pytest.raises(ShapeError, match=re.escape(
            "masks: expected images of at least 1 x 1 pixels, got (1, 1, 0, 8)")):
        SilhouetteTarget.from_masks(torch.zeros(1, 1, 0, 8))
    with pytest.raises(TypeError, match="^dtype: expected a floating-point dtype, got "
                                        "torch.int64$"):
        SilhouetteTarget.from_masks(torch.ones(1, 1, 4, 4), dtype=torch.long)
    # an empty batch is legal: nothing to count
    empty = SilhouetteTarget.from_masks(torch.ones(0, 1, 4, 4))
    assert float(silhouette_loss(torch.zeros(0, 3, 2), empty)) == 0.0


def test_module_and_composite_term_wire_the_options():
    masks = _random_masks(2, 10, 10, seed=13)
    target = SilhouetteTarget.from_masks(masks)
    points = torch.rand(2, 20, 2, generator=torch.Generator().manual_seed(14)) * 2 - 1
    module = SilhouetteLoss(penalty="l1", margin=0.0)
    expected = silhouette_loss(points, target, penalty="l1", margin=0.0)
    assert float(module(points, target)) == float(expected)
    composite = TexturePoseLoss({"silhouette": 2.0}, modules={"silhouette": module})
    out = composite(LossInputs(projected_vertices=points, silhouette=target))
    assert float(out.terms["silhouette"]) == float(expected)
    assert float(out.total) == pytest.approx(2.0 * float(expected))
    assert "silhouette" not in composite(LossInputs(projected_vertices=points)).terms


def test_a_limb_mirrored_in_depth_is_seen_by_the_side_views_silhouette_not_its_own():
    """The remedy's point: a forearm mirrored in depth in view 0's frame keeps view 0's
    image, so its own silhouette term barely changes (texture consistency's blind spot
    too), while a view 90 degrees to the side sees the forearm elsewhere."""
    import math

    from kornia_tpose.body.synthetic import synthetic_smpl
    from kornia_tpose.geometry.camera import WeakPerspectiveCamera
    from kornia_tpose.geometry.rotations import axis_angle_to_rotmat
    from kornia_tpose.render.rasterize import rasterize_mesh
    from kornia_tpose.training.fitting.depth_ambiguity import flip_bone_depth

    body = synthetic_smpl()
    pose = torch.zeros(1, 24, 3)
    pose[0, 0] = torch.tensor([math.pi, 0.0, 0.0])  # upright in view 0's frame (y down)
    pose[0, 16] = torch.tensor([0.0, 0.0, -1.2])  # the left arm down
    pose[0, 18] = torch.tensor([0.0, 1.3, 0.0])  # the elbow bent: the forearm comes forward
    rotmats = axis_angle_to_rotmat(pose)
    truth = body(pose=rotmats, pose_type="rotmat")
    flipped = body(pose=flip_bone_depth(rotmats, truth.joints, body.parents.tolist(), (18, 20)),
                   pose_type="rotmat")
    forearm = truth.joints[0, 20] - truth.joints[0, 18]
    assert float(forearm[2]) > 0.15  # mostly towards the camera: the mirror is a real change
    side = axis_angle_to_rotmat(torch.tensor([[0.0, math.pi / 2, 0.0]]))
    losses = {}
    for view, rotation in (("front", None), ("side", side)):
        camera = WeakPerspectiveCamera(torch.tensor([0.9]), torch.zeros(1, 2), rotation=rotation)
        fragments = rasterize_mesh(truth.vertices, body.faces, camera, (64, 64))
        target = SilhouetteTarget.from_masks((fragments.pix_to_face >= 0)[:, None].float())
        losses[view] = [float(silhouette_loss(camera.project(out.vertices), target))
                        for out in (truth, flipped)]
    front, side = losses["front"], losses["side"]
    assert front[1] < 2 * front[0]  # its own view: no joint moves in the image
    assert side[1] > 20 * side[0]  # the side view: the forearm points the other way
