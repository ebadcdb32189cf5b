"""The LBS functions against slow, obviously-correct loop implementations."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from kornia_tpose.body.lbs import (
    articulate,
    blend_shapes,
    kinematic_chain,
    lbs,
    pose_features,
    regress_joints,
    relative_transforms,
    shaped_joints,
    skin_vertices,
    skinning_transforms,
    stack_blend_dirs,
    tree_levels,
)
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat


def naive_chain(rotmats, joints, parents):
    """Forward kinematics one joint at a time with 4x4 homogeneous matrices."""
    b, j = rotmats.shape[:2]
    world = [None] * j
    for i in range(j):
        local = torch.eye(4, dtype=rotmats.dtype).repeat(b, 1, 1)
        local[:, :3, :3] = rotmats[:, i]
        offset = joints[:, i] - (joints[:, parents[i]] if parents[i] >= 0 else 0)
        local[:, :3, 3] = offset
        world[i] = local if parents[i] < 0 else world[parents[i]] @ local
    world = torch.stack(world, dim=1)
    return world[..., :3, :3], world[..., :3, 3]


def naive_skin(vertices, weights, transforms):
    """``v'_n = sum_j w_nj (R_j v_n + t_j)``, looping over vertices and joints. (B, N, 3)."""
    b, n = vertices.shape[:2]
    out = torch.zeros_like(vertices)
    for vi in range(n):
        for ji in range(weights.shape[1]):
            a = transforms[:, ji]
            out[:, vi] += weights[vi, ji] * (a[:, :, :3] @ vertices[:, vi, :, None])[..., 0]
            out[:, vi] += weights[vi, ji] * a[:, :, 3]
    return out


def random_tree(rng, j):
    return [-1] + [int(rng.integers(0, i)) for i in range(1, j)]


@pytest.mark.parametrize("parents", [
    [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21],
    [-1, 0, 1, 0, 2, 3, 1, 4],  # not sorted by depth: exercises the reordering
    "random",
])
def test_kinematic_chain_matches_loop(parents, dtype):
    rng = np.random.default_rng(0)
    if parents == "random":
        parents = random_tree(rng, 15)
    j = len(parents)
    rot = axis_angle_to_rotmat(torch.as_tensor(rng.normal(size=(3, j, 3)), dtype=dtype))
    joints = torch.as_tensor(rng.normal(size=(3, j, 3)), dtype=dtype)
    got_r, got_t = kinematic_chain(rot, joints, parents)
    exp_r, exp_t = naive_chain(rot, joints, parents)
    tol = 1e-5 if dtype == torch.float32 else 1e-12
    assert torch.allclose(got_r, exp_r, atol=tol) and torch.allclose(got_t, exp_t, atol=tol)


@pytest.mark.parametrize("canonical", [False, True])
def test_skinning_transforms_match_loop(canonical, dtype):
    """Against the 4x4 loop chain: [world_R | world_t - world_R J], the root replaced by
    the identity when canonical."""
    rng = np.random.default_rng(9)
    parents = [-1, 0, 1, 0, 2, 3, 1, 4]  # not sorted by depth
    rot = axis_angle_to_rotmat(torch.as_tensor(rng.normal(size=(3, 8, 3)), dtype=dtype))
    joints = torch.as_tensor(rng.normal(size=(3, 8, 3)), dtype=dtype)
    reference_rot = rot.clone()
    if canonical:
        reference_rot[:, 0] = torch.eye(3, dtype=dtype)
    world_r, world_t = naive_chain(reference_rot, joints, parents)
    expected = torch.cat([world_r, (world_t - (world_r @ joints[..., None])[..., 0])[..., None]],
                         -1)
    got, got_joints = skinning_transforms(rot, joints, parents, canonical=canonical)
    tol = {"atol": 1e-5, "rtol": 0} if dtype == torch.float32 else {"atol": 1e-12, "rtol": 0}
    torch.testing.assert_close(got, expected, **tol)
    torch.testing.assert_close(got_joints, world_t, **tol)


def test_tree_levels_rejects_bad_trees():
    with pytest.raises(ValueError, match="parents"):
        tree_levels((0, 0))
    with pytest.raises(ValueError, match=r"parents\[2\] < 2"):
        tree_levels((-1, 0, 3, 0))


@pytest.fixture(params=["one block", "blocks of 4 vertices"])
def blocks(request, monkeypatch):
    """Skinning in one block, or in many small ones (as for SMPL-size meshes)."""
    import kornia_tpose.kernels._dense as module

    if request.param != "one block":
        monkeypatch.setattr(module, "_MIN_BLOCK", 1)
        monkeypatch.setattr(module, "_BLOCK_BYTES", 12 * 2 * 4 * 8)
    return request.param


def test_skin_vertices_matches_loop(dtype, blocks):
    rng = np.random.default_rng(1)
    b, n, j = 2, 9, 5
    v = torch.as_tensor(rng.normal(size=(b, n, 3)), dtype=dtype)
    w = torch.as_tensor(rng.random((n, j)), dtype=dtype)
    a = torch.as_tensor(rng.normal(size=(b, j, 3, 4)), dtype=dtype)
    got = skin_vertices(v.transpose(1, 2).contiguous(), w, a).transpose(1, 2)
    tol = 1e-5 if dtype == torch.float32 else 1e-12
    assert torch.allclose(got, naive_skin(v, w, a), atol=tol)


def test_skin_vertices_on_threads_at_once_match_loop(blocks):
    """Each thread skins in its own kept block buffer: concurrent calls do not mix."""
    import threading

    rng = np.random.default_rng(11)
    cases = []
    for b in (2, 3):  # two batch sizes: different block layouts in the two threads
        v = torch.as_tensor(rng.normal(size=(b, 40, 3)), dtype=torch.float32)
        w = torch.as_tensor(rng.random((40, 5)), dtype=torch.float32)
        a = torch.as_tensor(rng.normal(size=(b, 5, 3, 4)), dtype=torch.float32)
        cases.append((v, w, a, naive_skin(v, w, a)))
    errors = []

    def work(case):
        v, w, a, expected = case
        for _ in range(200):
            got = skin_vertices(v.transpose(1, 2).contiguous(), w, a).transpose(1, 2)
            errors.append(float((got - expected).abs().max()))

    threads = [threading.Thread(target=work, args=(case,)) for case in cases]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert len(errors) == 400 and max(errors) < 1e-5


def test_skin_vertices_gradcheck_and_gradgradcheck(blocks):
    rng = np.random.default_rng(2)
    v = torch.as_tensor(rng.normal(size=(2, 3, 6)), dtype=torch.float64).requires_grad_()
    w = torch.as_tensor(rng.random((6, 4)), dtype=torch.float64).requires_grad_()
    a = torch.as_tensor(rng.normal(size=(2, 4, 3, 4)), dtype=torch.float64).requires_grad_()
    assert torch.autograd.gradcheck(skin_vertices, (v, w, a))
    assert torch.autograd.gradgradcheck(skin_vertices, (v, w, a))


def test_lbs_matches_loop_reference(blocks):
    """The whole chain, float64, against loops following the SMPL paper's equations."""
    rng = np.random.default_rng(3)
    n, j, k, b = 20, 6, 4, 2
    parents = [-1, 0, 1, 1, 0, 4]
    template = torch.as_tensor(rng.normal(size=(n, 3)))
    shapedirs = torch.as_tensor(rng.normal(size=(n, 3, k)) * 0.1)
    posedirs = torch.as_tensor(rng.normal(size=(n, 3, (j - 1) * 9)) * 0.1)
    regressor = torch.as_tensor(rng.random((j, n)))
    regressor /= regressor.sum(1, keepdim=True)
    weights = torch.as_tensor(rng.random((n, j)))
    weights /= weights.sum(1, keepdim=True)
    rot = axis_angle_to_rotmat(torch.as_tensor(rng.normal(size=(b, j, 3))))
    betas = torch.as_tensor(rng.normal(size=(b, k)))
    # The loop reference: shape, joints, pose correction, chain, skinning (SMPL Eq. 1-4).
    v_shaped = template + torch.einsum("nck,bk->bnc", shapedirs, betas)
    rest = torch.einsum("jn,bnc->bjc", regressor, v_shaped)
    feat = (rot[:, 1:] - torch.eye(3, dtype=torch.float64)).reshape(b, -1)
    v_posed = v_shaped + torch.einsum("ncp,bp->bnc", posedirs, feat)
    world_r, world_t = naive_chain(rot, rest, parents)
    trans = torch.cat([world_r, (world_t - (world_r @ rest[..., None])[..., 0])[..., None]], -1)
    expected = naive_skin(v_posed, weights, trans)

    cm = lambda d: d.permute(2, 1, 0).reshape(d.shape[2], -1)  # noqa: E731 coordinate-major
    out = lbs(rot, betas, stack_blend_dirs(template, cm(shapedirs), cm(posedirs)),
              regressor @ template,
              torch.einsum("jn,nck->kjc", regressor, shapedirs).reshape(k, -1), parents, weights)
    assert torch.allclose(out.vertices, expected, atol=1e-12)
    assert torch.allclose(out.joints, world_t, atol=1e-12)
    # the building blocks
    assert torch.allclose(shaped_joints(betas, regressor @ template,
                                        torch.einsum("jn,nck->kjc", regressor,
                                                     shapedirs).reshape(k, -1)), rest)
    assert torch.allclose(regress_joints(regressor, v_shaped), rest)
    assert torch.allclose(blend_shapes(betas, cm(shapedirs), template.t()).transpose(1, 2),
                          v_shaped)
    assert torch.allclose(pose_features(rot), feat)
    assert torch.allclose(relative_transforms(world_r, world_t, rest), trans)


def naive_articulate(rotmats, v_posed, rest, parents, weights, transl):
    """Posed and canonical vertices ``(B, N, 3)`` by loops: the full chain, and the chain
    with the root rotation replaced by the identity (SMPL Eq. 2-4, plus translation)."""

    def skinned(rot):
        world_r, world_t = naive_chain(rot, rest, parents)
        shift = world_t - (world_r @ rest[..., None])[..., 0]
        return naive_skin(v_posed, weights, torch.cat([world_r, shift[..., None]], -1))

    canonical_rot = rotmats.clone()
    canonical_rot[:, 0] = torch.eye(3, dtype=rotmats.dtype)
    return skinned(rotmats) + transl[:, None], skinned(canonical_rot)


@pytest.mark.parametrize("case", ["random", "rest pose", "batch 1, one joint per vertex",
                                  "tree not sorted by depth"])
def test_articulate_matches_loop_values_and_gradients(dtype, blocks, case):
    """Unnormalised weights (rows need not sum to one), global orientation and translation;
    values and the gradients of every input against autograd through the loops."""
    rng = np.random.default_rng(4)
    b, n, j = (1, 7, 5) if case.startswith("batch 1") else (3, 11, 5)
    parents = [-1, 0, 1, 0, 3]
    if case == "tree not sorted by depth":
        parents, j = [-1, 0, 1, 0, 2, 3, 1, 4], 8
    weights = torch.as_tensor(rng.random((n, j)) * 1.5, dtype=dtype)
    if case.startswith("batch 1"):  # a single non-zero weight per vertex, not 1
        weights = torch.zeros(n, j, dtype=dtype)
        weights[torch.arange(n), torch.as_tensor(rng.integers(0, j, n))] = 0.7
    scale = 0.0 if case == "rest pose" else 1.0
    rot = axis_angle_to_rotmat(torch.as_tensor(rng.normal(size=(b, j, 3)) * scale, dtype=dtype))
    v = torch.as_tensor(rng.normal(size=(b, n, 3)), dtype=dtype)
    rest = torch.as_tensor(rng.normal(size=(b, j, 3)), dtype=dtype)
    transl = torch.as_tensor(rng.normal(size=(b, 3)), dtype=dtype)
    inputs = [x.clone().requires_grad_() for x in (rot, v, rest, weights, transl)]
    references = [x.clone().requires_grad_() for x in (rot, v, rest, weights, transl)]
    out = articulate(inputs[0], inputs[1].transpose(1, 2).contiguous(), inputs[2], parents,
                     inputs[3], transl=inputs[4])
    posed, canonical = naive_articulate(*references[:3], parents, *references[3:])
    tol = {"atol": 1e-5, "rtol": 1e-5} if dtype == torch.float32 else {"atol": 1e-11, "rtol": 0}
    torch.testing.assert_close(out.vertices, posed, **tol)
    torch.testing.assert_close(out.canonical_vertices, canonical, **tol)
    assert out.canonical_vertices.is_contiguous() and out.vertices.is_contiguous()
    g_posed, g_canonical = torch.randn_like(posed), torch.randn_like(canonical)
    got = torch.autograd.grad((out.vertices * g_posed).sum()
                              + (out.canonical_vertices * g_canonical).sum(), inputs)
    expected = torch.autograd.grad((posed * g_posed).sum() + (canonical * g_canonical).sum(),
                                   references)
    for a, e in zip(got, expected, strict=True):
        torch.testing.assert_close(a, e, **tol)


def test_skin_vertices_backward_paths_agree(dtype, blocks):
    """The buffered backward and the differentiable one (``create_graph=True``) agree."""
    rng = np.random.default_rng(5)
    v = torch.as_tensor(rng.normal(size=(3, 3, 10)), dtype=dtype).requires_grad_()
    w = torch.as_tensor(rng.random((10, 4)), dtype=dtype).requires_grad_()
    a = torch.as_tensor(rng.normal(size=(3, 4, 3, 4)), dtype=dtype).requires_grad_()
    g = torch.as_tensor(rng.normal(size=(3, 3, 10)), dtype=dtype)
    fast = torch.autograd.grad((skin_vertices(v, w, a) * g).sum(), (v, w, a))
    graph = torch.autograd.grad((skin_vertices(v, w, a) * g).sum(), (v, w, a), create_graph=True)
    tol = {"atol": 1e-5, "rtol": 1e-5} if dtype == torch.float32 else {"atol": 1e-12, "rtol": 0}
    for x, y in zip(fast, graph, strict=True):
        torch.testing.assert_close(x, y.detach(), **tol)


def test_articulate_gradgradcheck():
    """Through the output placement (the block loop's double backward is checked above)."""
    rng = np.random.default_rng(6)
    parents = [-1, 0, 1]
    rot = axis_angle_to_rotmat(torch.as_tensor(rng.normal(size=(2, 3, 3)))).requires_grad_()
    v = torch.as_tensor(rng.normal(size=(2, 3, 5))).requires_grad_()
    rest = torch.as_tensor(rng.normal(size=(2, 3, 3))).requires_grad_()
    w = torch.as_tensor(rng.random((5, 3))).requires_grad_()
    transl = torch.as_tensor(rng.normal(size=(2, 3))).requires_grad_()

    def f(rot, v, rest, w, transl):
        out = articulate(rot, v, rest, parents, w, transl=transl)
        return out.vertices, out.canonical_vertices

    assert torch.autograd.gradcheck(f, (rot, v, rest, w, transl), fast_mode=True)
    assert torch.autograd.gradgradcheck(f, (rot, v, rest, w, transl), fast_mode=True)
