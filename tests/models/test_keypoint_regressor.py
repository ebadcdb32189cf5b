import pytest
import torch

from kornia_tpose.models import KeypointRegressor, MeanParameters, SmallConvBackbone


def test_starts_at_the_mean_parameters_with_zero_gain():
    net = KeypointRegressor(24, embed_dim=16, hidden=32, init_gain=0).eval()
    out = net(torch.randn(3, 24, 2), torch.rand(3, 24))
    mean = MeanParameters.default()
    torch.testing.assert_close(out.rotmats, mean.rotmats.expand(3, -1, -1, -1))
    torch.testing.assert_close(out.camera, mean.camera.expand(3, -1))


def test_missing_keypoints_are_ignored():
    torch.manual_seed(0)
    net = KeypointRegressor(24, embed_dim=16, hidden=32).eval()
    kp, conf = torch.randn(2, 24, 2), torch.ones(2, 24)
    conf[:, 5] = 0
    moved = kp.clone()
    moved[:, 5] = 1e3  # the placeholder of a missing keypoint must not matter
    torch.testing.assert_close(net(kp, conf).rot6d, net(moved, conf).rot6d)
    for filler in (float("nan"), float("inf")):  # not even when it is not finite
        moved[:, 5] = filler
        torch.testing.assert_close(net(kp, conf).rot6d, net(moved, conf).rot6d)
    kept = kp.clone()
    kept[:, 6] += 0.5  # a present one does
    assert not torch.allclose(net(kp, conf).rot6d, net(kept, conf).rot6d)


def test_image_backbone_and_errors():
    torch.manual_seed(0)
    net = KeypointRegressor(24, embed_dim=16, hidden=32,
                            image_backbone=SmallConvBackbone(width=4, depth=2, feature_dim=8))
    out = net(torch.randn(2, 24, 2), torch.ones(2, 24), torch.rand(2, 3, 16, 16))
    assert out.betas.shape == (2, 10)
    with pytest.raises(ValueError, match="images: required"):
        net(torch.randn(2, 24, 2), torch.ones(2, 24))
    plain = KeypointRegressor(24, embed_dim=16, hidden=32)
    with pytest.raises(ValueError, match="images: this KeypointRegressor has no image"):
        plain(torch.randn(2, 24, 2), torch.ones(2, 24), torch.rand(2, 3, 16, 16))
    with pytest.raises(ValueError, match="keypoints"):
        plain(torch.randn(2, 17, 2), torch.ones(2, 17))
    with pytest.raises(ValueError, match="confidence"):
        plain(torch.randn(2, 24, 2), torch.ones(3, 24))
