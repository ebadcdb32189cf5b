"""Gram-Schmidt of two zero or parallel 3-vectors has no rotation: rot6d_to_rotmat refuses it.

Before the check, ``rot6d_to_rotmat(torch.zeros(6))`` returned the zero matrix and
``[1, 0, 0, 0, 0, 0]`` ("columns") a matrix with two zero columns, silently; the body
models caught it (through pose_to_rotmat), but not decode_parameters nor IEFHead.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import torch

from kornia_tpose.core.check import ValueCheckError, value_checks
from kornia_tpose.geometry.rotations import rot6d_to_rotmat
from kornia_tpose.models import IEFHead, KeypointRegressor, decode_parameters

LAYOUTS = ["interleaved", "columns"]


def _pack(a1: np.ndarray, a2: np.ndarray, layout: str) -> torch.Tensor:
    """The 6D vector of two 3-vectors, packed by hand in ``layout``."""
    if layout == "interleaved":  # (R00, R01, R10, R11, R20, R21): the columns side by side
        return torch.from_numpy(np.stack([a1, a2], -1).reshape(*a1.shape[:-1], 6))
    return torch.from_numpy(np.concatenate([a1, a2], -1))


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("a1, a2", [
    ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),   # the reproducer: all zero
    ([1.0, 0.0, 0.0], [0.0, 0.0, 0.0]),   # the reproducer's "columns" sibling
    ([0.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
    ([1.0, 2.0, 3.0], [-2.0, -4.0, -6.0]),  # anti-parallel
    ([1.0, 2.0, 3.0], [0.5, 1.0, 1.5]),
])
def test_zero_or_parallel_vectors_are_refused(layout, a1, a2):
    rot6d = _pack(np.array(a1), np.array(a2), layout).float()
    with pytest.raises(ValueCheckError, match=r"^rot6d: expected two linearly independent "
                       r"3-vectors per rotation, got 1 of 1 zero or parallel"):
        rot6d_to_rotmat(rot6d, layout)


def test_the_message_names_the_argument_count_and_first_index():
    good = torch.tensor([1.0, 0.0, 0.0, 1.0, 0.0, 0.0])  # interleaved identity
    rot6d = good.repeat(3, 4, 1)
    rot6d[1, 2] = 0.0
    rot6d[2, 0, :] = torch.tensor([1.0, 2.0, 0.0, 0.0, 0.0, 0.0])  # a1 = (1, 0, 0) = a2 / 2
    with pytest.raises(ValueCheckError, match=re.escape(
            "pose6d: expected two linearly independent 3-vectors per rotation, got 2 of 12 "
            "zero or parallel (the first at index (1, 2))")):
        rot6d_to_rotmat(rot6d, name="pose6d")


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("layout", LAYOUTS)
def test_the_tolerance_is_on_the_sine_of_their_angle(dtype, layout):
    # a2 is a1 turned by `angle` in a random plane, both of random lengths: refused below
    # the documented sine (1000 eps), a rotation above it (compared with numpy's QR)
    g = np.random.default_rng(0)
    eps = torch.finfo(dtype).eps
    for sine, refused in ((0.0, True), (100 * eps, True), (900 * eps, True),
                          (1100 * eps, False), (1e-2, False), (1.0, False)):
        u = g.normal(size=3)
        u /= np.linalg.norm(u)
        v = np.cross(u, g.normal(size=3))
        v /= np.linalg.norm(v)
        angle = math.asin(sine)
        a1 = u * g.uniform(0.1, 10)
        a2 = (math.cos(angle) * u + math.sin(angle) * v) * g.uniform(0.1, 10)
        rot6d = _pack(a1, a2, layout).to(dtype)
        if refused:
            with pytest.raises(ValueCheckError, match="zero or parallel"):
                rot6d_to_rotmat(rot6d, layout)
            continue
        got = rot6d_to_rotmat(rot6d, layout).double().numpy()
        q, r = np.linalg.qr(np.stack([a1, a2], 1))
        q = q * np.sign(np.diag(r))  # Gram-Schmidt's Q: R with a positive diagonal
        ref = np.stack([q[:, 0], q[:, 1], np.cross(q[:, 0], q[:, 1])], 1)
        np.testing.assert_allclose(got, ref, rtol=0, atol=8 * eps / sine)


def test_a_vector_too_short_to_normalise_is_refused():
    # below the dtype's epsilon the old clamp made columns shorter than 1, silently
    rot6d = torch.tensor([1e-8, 0.0, 0.0, 0.0, 1.0, 0.0])
    with pytest.raises(ValueCheckError, match="got 1 of 1 zero or parallel"):
        rot6d_to_rotmat(rot6d, "columns")
    with value_checks(False):
        column = rot6d_to_rotmat(rot6d, "columns")[:, 0]
    assert float(column.norm()) < 0.5  # what it would have given: not a rotation


def test_skipped_without_value_checks_under_vmap_and_on_meta():
    zero = torch.zeros(2, 6)
    with value_checks(False):
        assert torch.equal(rot6d_to_rotmat(zero), torch.zeros(2, 3, 3))
    out = torch.func.vmap(rot6d_to_rotmat)(zero)  # batched tensors cannot be read
    assert torch.equal(out, torch.zeros(2, 3, 3))
    assert rot6d_to_rotmat(torch.zeros(2, 6, device="meta")).shape == (2, 3, 3)
    assert rot6d_to_rotmat(torch.zeros(0, 6)).shape == (0, 3, 3)


def test_non_finite_values_are_left_to_the_finiteness_checks():
    rot6d = torch.tensor([[float("nan"), 0, 0, 1, 0, 0], [1.0, 0, 0, 1, 0, 0]])
    out = rot6d_to_rotmat(rot6d)
    assert out[0].isnan().any() and torch.equal(out[1], torch.eye(3))


def test_decode_parameters_and_the_head_name_their_output():
    params = torch.zeros(2, 24 * 6 + 10 + 3)
    with pytest.raises(ValueCheckError, match=re.escape(
            "params (its 6D rotations, (B, J=24, 6)): expected two linearly independent "
            "3-vectors per rotation, got 48 of 48 zero or parallel (the first at index "
            "(0, 0))")):
        decode_parameters(params, 24, 10)
    head = IEFHead(8, num_joints=2, num_betas=1, iterations=1, hidden=4).eval()
    with torch.no_grad():  # a head whose output is the zero vector: no rotation
        head.init_params.zero_()
        for layer in (head.dec_pose, head.dec_betas, head.dec_camera):
            layer.weight.zero_()
    with pytest.raises(ValueCheckError, match=r"^IEFHead output \(its 6D rotations"):
        head(torch.randn(3, 8))


def test_a_networks_normal_outputs_never_trip_it():
    # random initialisations (the default gain and a large one), then training steps
    torch.manual_seed(0)
    for gain in (0.01, 1.0):
        net = KeypointRegressor(24, embed_dim=32, hidden=64, init_gain=gain)
        optimiser = torch.optim.Adam(net.parameters(), lr=1e-2)
        for _ in range(20):
            out = net(torch.randn(16, 24, 2), torch.rand(16, 24))
            loss = (out.rot6d - torch.randn_like(out.rot6d)).square().mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
        det = torch.linalg.det(out.rotmats.detach().double())
        torch.testing.assert_close(det, torch.ones_like(det), atol=1e-5, rtol=0)


def test_the_gradient_flows_as_before():
    x = torch.randn(4, 6, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(rot6d_to_rotmat, (x,))


def test_compiles_into_one_graph():
    # torch.compile / torch.export cannot branch on a value: the check steps aside there
    compiled = torch.compile(rot6d_to_rotmat, backend="eager", fullgraph=True)
    x = torch.randn(3, 6)
    torch.testing.assert_close(compiled(x), rot6d_to_rotmat(x))
