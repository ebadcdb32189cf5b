"""The regression heads' data flow and the backbone's stages, against their documentation.

The existing tests build the heads with the default output gain (0.01), at which an
estimate that is not fed back, or a confidence that is not passed on, changes the
output by less than the test tolerances; these tests use a gain of 1 and compare with
independent references (a loop written out in numpy).
"""

import numpy as np
import torch

from kornia_tpose.models import IEFHead, KeypointRegressor, SmallConvBackbone


def _linear(layer, x):
    return x @ layer.weight.detach().numpy().T + layer.bias.detach().numpy()


def _relu(x):
    return np.maximum(x, 0.0)


def test_ief_feeds_each_estimate_back_into_the_next_iteration():
    torch.manual_seed(0)
    head = IEFHead(5, num_joints=2, num_betas=2, iterations=4, hidden=7, dropout=0.0,
                   init_gain=1.0).double().eval()
    features = torch.randn(3, 5, dtype=torch.float64)
    out = head(features)

    # theta_{t+1} = theta_t + decoders(MLP([feature, theta_t])), from the mean, in numpy
    f = features.numpy()
    theta = np.broadcast_to(head.init_params.double().numpy(), (3, head.param_dim))
    first, second = head.fc[0], head.fc[3]
    for t in range(4):
        hidden = _relu(_linear(second, _relu(_linear(first, np.concatenate([f, theta], 1)))))
        delta = np.concatenate([_linear(head.dec_pose, hidden), _linear(head.dec_betas, hidden),
                                _linear(head.dec_camera, hidden)], 1)
        theta = theta + delta
        np.testing.assert_allclose(out.iterations[t].detach().numpy(), theta, rtol=0,
                                   atol=1e-12)
    np.testing.assert_allclose(out.camera.detach().numpy(), theta[:, -3:], rtol=0, atol=1e-12)
    # each step depends on the estimate it starts from: the steps are not all the same
    steps = np.diff(np.stack([p.detach().numpy() for p in out.iterations]), axis=0)
    assert np.abs(steps[1] - steps[0]).max() > 1e-3


def test_keypoint_regressor_tells_a_missing_keypoint_from_one_at_the_origin():
    torch.manual_seed(0)
    net = KeypointRegressor(4, embed_dim=8, num_joints=2, num_betas=1, hidden=16,
                            dropout=0.0, init_gain=1.0).double().eval()
    keypoints = torch.randn(2, 4, 2, dtype=torch.float64)
    keypoints[:, 1] = 0.0
    present = torch.ones(2, 4, dtype=torch.float64)
    missing = present.clone()
    missing[:, 1] = 0.0
    # a detection at the image centre is evidence; a missing one is none: the network
    # sees the confidence, so the two inputs give different outputs
    a, b = net(keypoints, present), net(keypoints, missing)
    assert (a.rot6d - b.rot6d).abs().max() > 1e-6
    assert (a.camera - b.camera).abs().max() > 1e-6


def test_small_backbone_has_depth_stages_each_halving_the_size_and_doubling_the_width():
    # "Each of depth stages halves the resolution and doubles the width (from width)":
    # a stride-2 convolution with padding 1 maps a side n to ceil(n / 2)
    for depth, (height, width) in ((1, (16, 16)), (3, (40, 24)), (4, (33, 64))):
        net = SmallConvBackbone(width=4, depth=depth, feature_dim=8)
        maps = net.features(torch.rand(2, 3, height, width))
        h, w = height, width
        for _ in range(depth):
            h, w = -(-h // 2), -(-w // 2)
        assert maps.shape == (2, 4 * 2 ** (depth - 1), h, w), (depth, maps.shape)
        assert net.project.in_features == 4 * 2 ** (depth - 1)
