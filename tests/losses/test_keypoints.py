import pytest
import torch

from kornia_tpose.core.check import ShapeError
from kornia_tpose.geometry.camera import WeakPerspectiveCamera, pixels_to_normalized
from kornia_tpose.losses import KeypointLoss, apply_penalty, keypoint_loss


def _naive(projected, keypoints, conf, penalty):
    num, den = 0.0, 0.0
    for b in range(keypoints.shape[0]):
        for k in range(keypoints.shape[1]):
            err = sum(
                float(apply_penalty(projected[b, k, d] - keypoints[b, k, d], penalty, 0.01))
                for d in range(2)
            )
            num += float(conf[b, k]) * err
            den += float(conf[b, k])
    return num / den if den > 0 else 0.0


@pytest.mark.parametrize("penalty", ["l1", "l2", "charbonnier"])
def test_matches_naive_loop_with_camera(penalty, dtype, device):
    g = torch.Generator().manual_seed(0)
    joints = torch.randn(3, 5, 3, generator=g).to(dtype=dtype, device=device)
    cam_vec = torch.rand(3, 3, generator=g).to(dtype=dtype, device=device)
    cam = WeakPerspectiveCamera.from_vector(cam_vec)
    keypoints = torch.randn(3, 5, 2, generator=g).to(dtype=dtype, device=device)
    conf = torch.rand(3, 5, generator=g).to(dtype=dtype, device=device)
    conf[0, 1] = 0
    loss = keypoint_loss(joints, keypoints, conf, camera=cam, penalty=penalty, eps=0.01)
    projected = cam.scale[:, None, None] * joints[..., :2] + cam.translation[:, None]
    expected = _naive(projected.cpu(), keypoints.cpu(), conf.cpu(), penalty)
    tol = 1e-5 if dtype == torch.float32 else 1e-12
    assert abs(float(loss) - expected) < tol * max(1.0, expected)
    # the SPIN layout (confidence as the last column) gives the same value
    stacked = torch.cat([keypoints, conf[..., None]], dim=-1)
    torch.testing.assert_close(
        keypoint_loss(joints, stacked, camera=cam, penalty=penalty, eps=0.01), loss
    )


def test_convention_normalised_coordinates():
    # a keypoint given in pixels converts with pixels_to_normalized; a projection onto
    # the image centre of a 224 x 224 crop is pixel (111.5, 111.5)
    joints = torch.zeros(1, 1, 3, dtype=torch.float64)
    cam = WeakPerspectiveCamera.from_vector(torch.tensor([[1.0, 0.0, 0.0]], dtype=torch.float64))
    pixel = torch.tensor([[[111.5, 111.5]]], dtype=torch.float64)
    keypoints = pixels_to_normalized(pixel, (224, 224))
    assert float(keypoint_loss(joints, keypoints, camera=cam)) == 0.0


def test_missing_keypoints_do_not_count_and_all_missing_is_zero():
    pred = torch.zeros(1, 3, 2, dtype=torch.float64, requires_grad=True)
    keypoints = torch.tensor([[[0.1, 0.0], [5.0, 5.0], [0.0, 0.1]]], dtype=torch.float64)
    conf = torch.tensor([[1.0, 0.0, 1.0]], dtype=torch.float64)
    torch.testing.assert_close(
        keypoint_loss(pred, keypoints, conf, penalty="l1"), torch.tensor(0.1).double()
    )
    loss = keypoint_loss(pred, keypoints, torch.zeros_like(conf))
    loss.backward()
    assert float(loss.detach()) == 0.0 and bool((pred.grad == 0).all())


@pytest.mark.parametrize("penalty", ["l1", "l2", "charbonnier"])
def test_gradcheck(penalty):
    joints = torch.randn(2, 4, 3, dtype=torch.float64, requires_grad=True)
    cam_vec = torch.rand(2, 3, dtype=torch.float64, requires_grad=True)
    keypoints = torch.randn(2, 4, 2, dtype=torch.float64)
    conf = torch.rand(2, 4, dtype=torch.float64)
    assert torch.autograd.gradcheck(
        lambda j, c: keypoint_loss(
            j, keypoints, conf, camera=WeakPerspectiveCamera.from_vector(c),
            penalty=penalty, eps=0.1,
        ),
        (joints, cam_vec),
    )


def test_module_and_bad_input():
    pred = torch.randn(2, 4, 2)
    keypoints = torch.randn(2, 4, 2)
    torch.testing.assert_close(KeypointLoss(penalty="l1")(pred, keypoints),
                               keypoint_loss(pred, keypoints, penalty="l1"))
    with pytest.raises(ShapeError, match="confidence"):
        keypoint_loss(pred, keypoints, torch.ones(2, 5))
    with pytest.raises(ValueError, match="confidence"):
        keypoint_loss(pred, torch.randn(2, 4, 3), torch.ones(2, 4))
    with pytest.raises(ValueError, match="keypoints"):
        keypoint_loss(pred, torch.randn(2, 4, 4))
    with pytest.raises(ShapeError, match="points"):
        keypoint_loss(torch.randn(2, 5, 2), keypoints)
    with pytest.raises(ShapeError, match="points"):
        keypoint_loss(pred, keypoints, camera=WeakPerspectiveCamera.from_vector(torch.ones(2, 3)))


def test_keypoints_in_pixels_are_refused_naming_the_conversion():
    # a researcher's detections in pixels of a 224 x 224 crop, passed as they are
    pred = torch.zeros(1, 3, 2, dtype=torch.float64)
    pixels = torch.tensor([[[111.5, 40.0], [90.0, 180.0], [130.0, 200.0]]], dtype=torch.float64)
    with pytest.raises(ValueError, match=r"keypoints: expected normalised .*largest 200"
                       r".*pixels_to_normalized"):
        keypoint_loss(pred, pixels)
    # converted, they are accepted, and so is a keypoint up to the bound off the image
    assert float(keypoint_loss(pred, pixels_to_normalized(pixels, (224, 224)))) > 0
    near = torch.tensor([[[-4.0, 0.0], [0.0, 3.9], [1.5, -2.0]]], dtype=torch.float64)
    assert float(keypoint_loss(pred, near)) > 0
    # a missing keypoint (confidence 0) may hold anything, pixels included
    conf = torch.tensor([[0.0, 0.0, 0.0]], dtype=torch.float64)
    assert float(keypoint_loss(pred, pixels, conf)) == 0.0
    # the check is a value check: off, the documented loss of the raw values comes back
    from kornia_tpose.core.check import value_checks

    with value_checks(False):
        expected = float(((pixels - pred) ** 2).sum(-1).mean())
        assert float(keypoint_loss(pred, pixels)) == pytest.approx(expected)
