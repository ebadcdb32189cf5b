"""Property tests of linear blend skinning against a per-vertex float64 loop of SMPL.

The reference is written from the docstring of :mod:`kornia_tpose.body.lbs`, one
vertex and one joint at a time, with plain float64 tensor operations (so that autograd
differentiates it independently of the library's hand-written backwards):

1. ``v_shaped = T + sum_k beta_k S_k`` and ``J = J_T + sum_k beta_k J_S,k``;
2. ``v_posed = v_shaped + sum_p f_p P_p`` with ``f`` the row-major ``R_j - I`` of
   joints ``1..J-1``;
3. ``G_0 = [R_0 | J_0]``, ``G_j = G_parent [R_j | J_j - J_parent]`` and
   ``A_j x = G_j (x - J_j)``;
4. ``v_n = sum_j w_nj A_j v_posed_n + transl`` and the joints ``G_j 0 + transl``; the
   canonical body is the same with ``R_0 = I`` and no translation.

Trees: random parents with ``parents[0] = -1`` and ``parents[j] < j`` (``J`` in
``1..8``), ``N`` in ``1..20`` vertices, ``K`` in ``0..4`` shape coefficients, with and
without a :class:`~kornia_tpose.kernels.KernelCache` (with one the native kernels run
where they are built), in float32 and float64.

Tolerances: a posed coordinate is a chain of at most ``J`` compositions of rotations
(entries <= 1) applied to values of magnitude at most ``M`` (the largest coordinate of
the shaped body and joints), each composition adding a few roundings of ``M``, then a
sum over at most ``J`` weights ``<= w_max``: an error below ``16 J (J + 1) w_max M eps``.
float32 results are compared with the float64 reference of the same float32 inputs.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

hypothesis = pytest.importorskip("hypothesis")
scipy_rotation = pytest.importorskip("scipy.spatial.transform")
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra import numpy as hnp  # noqa: E402
from property_settings import DTYPES, EPS, normal_floats, property_settings  # noqa: E402

from kornia_tpose.body.lbs import kinematic_chain, lbs, skinning_transforms  # noqa: E402
from kornia_tpose.kernels import KernelCache  # noqa: E402

Rotation = scipy_rotation.Rotation
SETTINGS = property_settings(40)
VALUES = normal_floats(-1.0, 1.0)


@st.composite
def trees(draw):
    joints = draw(st.integers(1, 8))
    return [-1] + [draw(st.integers(0, j - 1)) for j in range(1, joints)]


@st.composite
def bodies(draw, dtype):
    parents = draw(trees())
    joints = len(parents)
    batch, verts, k = draw(st.integers(1, 3)), draw(st.integers(1, 20)), draw(st.integers(0, 4))
    arrays = lambda shape, el=VALUES: draw(hnp.arrays(np.float64, shape, elements=el))  # noqa
    quats = arrays((batch, joints, 4))
    hypothesis.assume(np.all(np.linalg.norm(quats, axis=-1) > 1e-3))
    rotmats = Rotation.from_quat(quats.reshape(-1, 4)).as_matrix().reshape(batch, joints, 3, 3)
    rows = 1 + k + (joints - 1) * 9
    blend_dirs = arrays((rows, 3 * verts))
    blend_dirs[1:] *= 0.1  # directions smaller than the template, as in SMPL
    weights = arrays((verts, joints), st.floats(0.0, 1.0))
    weights[weights < 0.3] = 0.0  # sparse, some vertices with no weight at all
    if draw(st.booleans()):  # SMPL's: rows that sum to one
        sums = weights.sum(-1, keepdims=True)
        weights = np.where(sums > 0, weights / np.where(sums > 0, sums, 1.0), 1.0 / joints)
    to = lambda a: torch.from_numpy(np.ascontiguousarray(a)).to(dtype)  # noqa: E731
    return dict(
        rotmats=to(rotmats), betas=to(arrays((batch, k))), blend_dirs=to(blend_dirs),
        joint_template=to(arrays((joints, 3))), joint_shapedirs=to(0.1 * arrays((k, joints * 3))),
        parents=parents, lbs_weights=to(weights),
        transl=to(arrays((batch, 3))) if draw(st.booleans()) else None,
    )


def reference_lbs(rotmats, betas, blend_dirs, joint_template, joint_shapedirs, parents,
                  lbs_weights, transl, canonical=False):
    """The module docstring's SMPL, one vertex and one joint at a time (float64 tensors)."""
    batch, joints = rotmats.shape[:2]
    verts = blend_dirs.shape[1] // 3
    k = betas.shape[1]
    eye = torch.eye(3, dtype=torch.float64)
    out_v, out_j = [], []
    for b in range(batch):
        rest_j = [joint_template[j] + sum((betas[b, c] * joint_shapedirs[c, 3 * j:3 * j + 3]
                                           for c in range(k)), torch.zeros(3, dtype=torch.float64))
                  for j in range(joints)]
        rots = [eye if (canonical and j == 0) else rotmats[b, j] for j in range(joints)]
        features = torch.cat([(rotmats[b, j] - eye).reshape(9) for j in range(1, joints)]) \
            if joints > 1 else torch.zeros(0, dtype=torch.float64)
        world_r, world_t = [], []
        for j in range(joints):
            local_t = rest_j[j] if parents[j] < 0 else rest_j[j] - rest_j[parents[j]]
            if parents[j] < 0:
                world_r.append(rots[j])
                world_t.append(local_t)
            else:
                p = parents[j]
                world_r.append(world_r[p] @ rots[j])
                world_t.append(world_r[p] @ local_t + world_t[p])
        shift = torch.zeros(3, dtype=torch.float64) if (transl is None or canonical) \
            else transl[b]
        vb = []
        for n in range(verts):
            column = [n, verts + n, 2 * verts + n]  # coordinate-major (3, N)
            v = blend_dirs[0, column].clone()
            for c in range(k):
                v = v + betas[b, c] * blend_dirs[1 + c, column]
            for f in range(features.shape[0]):
                v = v + features[f] * blend_dirs[1 + k + f, column]
            posed = torch.zeros(3, dtype=torch.float64)
            for j in range(joints):
                posed = posed + lbs_weights[n, j] * (world_r[j] @ (v - rest_j[j]) + world_t[j])
            vb.append(posed + shift)
        out_v.append(torch.stack(vb))
        out_j.append(torch.stack([world_t[j] + shift for j in range(joints)]))
    return torch.stack(out_v), torch.stack(out_j)


def _tol(dtype, body):
    joints = len(body["parents"])
    scale = max(float(body["blend_dirs"].abs().sum(0).max()), 1.0) \
        + max(float(body["joint_template"].abs().max()), 1.0) * joints
    w_max = max(float(body["lbs_weights"].sum(-1).max()), 1.0)
    return 16 * joints * (joints + 1) * w_max * scale * EPS[dtype]


@SETTINGS
@given(data=st.data(), dtype=st.sampled_from(DTYPES), cached=st.booleans())
def test_lbs_is_the_per_vertex_loop(data, dtype, cached):
    body = data.draw(bodies(dtype))
    out = lbs(body["rotmats"], body["betas"], body["blend_dirs"], body["joint_template"],
              body["joint_shapedirs"], body["parents"], body["lbs_weights"],
              transl=body["transl"], cache=KernelCache() if cached else None)
    double = {name: (v.double() if isinstance(v, torch.Tensor) else v)
              for name, v in body.items()}
    ref_v, ref_j = reference_lbs(**double)
    can_v, can_j = reference_lbs(**double, canonical=True)
    tol = _tol(dtype, body)
    for got, ref in [(out.vertices, ref_v), (out.joints, ref_j),
                     (out.canonical_vertices, can_v), (out.canonical_joints, can_j)]:
        assert got.dtype == dtype and got.shape == ref.shape
        np.testing.assert_allclose(got.double().numpy(), ref.numpy(), rtol=0, atol=tol)


@settings(SETTINGS, max_examples=20)
@given(data=st.data(), cached=st.booleans())
def test_lbs_gradient_is_the_loops_gradient(data, cached):
    """Gradients of a random projection of the vertices and joints (float64).

    Both are sums of the same terms; their derivatives carry the rounding of the
    forward amplified by no more than the magnitudes above: the tolerance of the
    forward, times the largest projection weight (1).
    """
    body = data.draw(bodies(torch.float64))
    leaves = {name: body[name].clone().requires_grad_(True)
              for name in ("rotmats", "betas", "blend_dirs", "joint_template",
                           "joint_shapedirs", "lbs_weights")}
    if body["transl"] is not None:
        leaves["transl"] = body["transl"].clone().requires_grad_(True)
    probe_v = torch.from_numpy(data.draw(hnp.arrays(
        np.float64, (body["rotmats"].shape[0], body["lbs_weights"].shape[0], 3),
        elements=VALUES)))
    probe_j = torch.from_numpy(data.draw(hnp.arrays(
        np.float64, (body["rotmats"].shape[0], len(body["parents"]), 3), elements=VALUES)))
    args = dict(body, **leaves)
    out = lbs(args["rotmats"], args["betas"], args["blend_dirs"], args["joint_template"],
              args["joint_shapedirs"], args["parents"], args["lbs_weights"],
              transl=args["transl"], cache=KernelCache() if cached else None)
    loss = (out.vertices * probe_v).sum() + (out.joints * probe_j).sum() \
        + (out.canonical_vertices * probe_v).sum()
    grads = torch.autograd.grad(loss, list(leaves.values()), allow_unused=True)
    ref_v, ref_j = reference_lbs(**args)
    can_v, _ = reference_lbs(**args, canonical=True)
    ref_loss = (ref_v * probe_v).sum() + (ref_j * probe_j).sum() + (can_v * probe_v).sum()
    ref_grads = torch.autograd.grad(ref_loss, list(leaves.values()), allow_unused=True)
    tol = _tol(torch.float64, body) * 3 * max(body["lbs_weights"].shape[0], 1)
    for name, got, ref in zip(leaves, grads, ref_grads):
        got = torch.zeros_like(leaves[name]) if got is None else got
        ref = torch.zeros_like(leaves[name]) if ref is None else ref
        np.testing.assert_allclose(got.numpy(), ref.numpy(), rtol=0, atol=tol, err_msg=name)


@SETTINGS
@given(data=st.data(), dtype=st.sampled_from(DTYPES), canonical=st.booleans())
def test_kinematic_chain_and_skinning_transforms_are_the_loop(data, dtype, canonical):
    parents = data.draw(trees())
    joints, batch = len(parents), data.draw(st.integers(1, 3))
    quats = data.draw(hnp.arrays(np.float64, (batch * joints, 4), elements=VALUES))
    hypothesis.assume(np.all(np.linalg.norm(quats, axis=-1) > 1e-3))
    rotmats = torch.from_numpy(Rotation.from_quat(quats).as_matrix().reshape(
        batch, joints, 3, 3)).to(dtype)
    rest = torch.from_numpy(data.draw(hnp.arrays(np.float64, (batch, joints, 3),
                                                 elements=VALUES))).to(dtype)
    world_r, world_j = kinematic_chain(rotmats, rest, parents)
    transforms, posed = skinning_transforms(rotmats, rest, parents, canonical=canonical)
    r, x = rotmats.double().numpy(), rest.double().numpy()
    tol = 16 * joints * (joints + 1) * EPS[dtype]
    for b in range(batch):
        wr, wj = [None] * joints, [None] * joints
        for j in range(joints):
            p = parents[j]
            if p < 0:
                wr[j], wj[j] = r[b, j], x[b, j]
            else:
                wr[j] = wr[p] @ r[b, j]
                wj[j] = wj[p] + wr[p] @ (x[b, j] - x[b, p])
        np.testing.assert_allclose(world_r[b].double().numpy(), np.stack(wr), rtol=0, atol=tol)
        np.testing.assert_allclose(world_j[b].double().numpy(), np.stack(wj), rtol=0, atol=tol)
        # the rest-to-posed transforms, [R_w | J_w - R_w J_rest], of the (canonical) chain
        if canonical:
            r0 = np.eye(3)
            for j in range(joints):
                p = parents[j]
                if p < 0:
                    wr[j], wj[j] = r0, x[b, j]
                else:
                    wr[j] = wr[p] @ r[b, j]
                    wj[j] = wj[p] + wr[p] @ (x[b, j] - x[b, p])
        ref = np.stack([np.concatenate([wr[j], (wj[j] - wr[j] @ x[b, j])[:, None]], 1)
                        for j in range(joints)])
        np.testing.assert_allclose(transforms[b].double().numpy(), ref, rtol=0, atol=tol)
        np.testing.assert_allclose(posed[b].double().numpy(), np.stack(wj), rtol=0, atol=tol)
