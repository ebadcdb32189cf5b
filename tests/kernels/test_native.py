"""The native fused skinning kernel against loops and against the PyTorch path."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
import torch

import kornia_tpose.kernels._native as fs
from kornia_tpose.body.lbs import _chain_columns, articulate
from kornia_tpose.body.synthetic import synthetic_smpl
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat
from kornia_tpose.kernels import KernelCache, native_available, native_path, parallel
from kornia_tpose.kernels._native import (
    MAX_SLOTS,
    FusedSkinning,
    SkinningInputs,
    skinning_slots,
)
from kornia_tpose.kernels.parallel import openmp_team_entry

needs_native = pytest.mark.skipif(
    not native_available(),
    reason="the native kernel is not built or this CPU has neither AVX-512F nor AVX2 + FMA")


def _variants():
    """The kernel's variants this CPU runs (their ISA_* numbers), as pytest params."""
    if not native_available():
        return []
    names = {fs._native.ISA_AVX2: "avx2", fs._native.ISA_AVX512: "avx512"}
    best = fs._native.ISA_AVX512 if fs._native.isa() == "avx512" else fs._native.ISA_AVX2
    return [pytest.param(isa, id=names[isa]) for isa in names if isa <= best]


@pytest.fixture(params=_variants() or [pytest.param(None, id="no kernel")])
def variant(request, monkeypatch):
    """Each variant of the kernel the CPU runs (AVX2, and AVX-512F where it has it)."""
    monkeypatch.setattr(fs, "_ISA", request.param)
    return request.param


def sparse_weights(rng, n, j, max_nonzero):
    """Rows with 1..max_nonzero nonzero weights on random joints, summing to about 1."""
    w = np.zeros((n, j))
    for i in range(n):
        k = int(rng.integers(1, max_nonzero + 1))
        w[i, rng.choice(j, size=k, replace=False)] = rng.dirichlet(np.ones(k)) * rng.uniform(
            0.8, 1.2)  # sums other than 1 exercise the s_n c_0 offset
    return w


def random_tree(rng, j):
    return [-1] + [int(rng.integers(0, i)) for i in range(1, j)]


def loop_reference(rotmats, v_posed, rest_joints, parents, weights, transl):
    """Posed and canonical vertices, float64, one joint and vertex at a time (4x4 chain)."""
    b, j = rotmats.shape[:2]
    out, canon = [], []
    for case in range(b):
        def chain(root_rotation, case=case):
            world = [None] * j
            for i in range(j):
                local = torch.eye(4, dtype=torch.float64)
                local[:3, :3] = root_rotation if i == 0 else rotmats[case, i]
                local[:3, 3] = rest_joints[case, i] - (
                    rest_joints[case, parents[i]] if parents[i] >= 0 else 0)
                world[i] = local if parents[i] < 0 else world[parents[i]] @ local
            relative = []
            for i in range(j):
                a = world[i].clone()
                a[:3, 3] -= a[:3, :3] @ rest_joints[case, i]
                relative.append(a)
            return relative

        def skin(transforms, case=case):
            v = v_posed[case].t()  # (N, 3)
            result = torch.zeros_like(v)
            for n in range(v.shape[0]):
                for i in range(j):
                    a = transforms[i]
                    result[n] += weights[n, i] * (a[:3, :3] @ v[n] + a[:3, 3])
            return result

        canon.append(skin(chain(torch.eye(3, dtype=torch.float64))))
        posed = skin(chain(rotmats[case, 0]))
        out.append(posed if transl is None else posed + transl[case])
    return torch.stack(out), torch.stack(canon)


def problem(seed, b, n, j, max_nonzero, with_transl):
    rng = np.random.default_rng(seed)
    parents = random_tree(rng, j)
    rotmats = axis_angle_to_rotmat(torch.as_tensor(rng.normal(size=(b, j, 3)) * 0.6))
    v_posed = torch.as_tensor(rng.normal(size=(b, 3, n)))
    rest = torch.as_tensor(rng.normal(size=(b, j, 3)) * 0.3)
    weights = torch.as_tensor(sparse_weights(rng, n, j, max_nonzero))
    transl = torch.as_tensor(rng.normal(size=(b, 3))) if with_transl else None
    return rotmats, v_posed, rest, parents, weights, transl


def f32(x):
    return None if x is None else x.to(torch.float32)


def test_slots_hold_each_vertex_nonzero_weights_in_joint_order():
    rng = np.random.default_rng(0)
    w = torch.as_tensor(sparse_weights(rng, 50, 7, 4))
    # float64 weights keep float64 slots (the float64 kernel's), any other dtype float32
    assert skinning_slots(w.half()).weights.dtype == torch.float32
    assert skinning_slots(w.float()).weights.dtype == torch.float32
    slots = skinning_slots(w)
    assert slots.num_slots == int((w != 0).sum(1).max())
    assert slots.joints.dtype == torch.int32 and slots.weights.dtype == torch.float64
    dense = torch.zeros(50, 7, dtype=torch.float64)
    for q in range(slots.num_slots):
        dense[torch.arange(50), slots.joints[q].long()] += slots.weights[q]
    torch.testing.assert_close(dense, w, atol=0, rtol=0)
    for n in range(50):  # used slots first, joints increasing; unused ones weigh 0
        used = slots.weights[:, n] != 0
        assert bool(used[: int(used.sum())].all())
        joints = slots.joints[: int(used.sum()), n].tolist()
        assert joints == sorted(joints) == torch.nonzero(w[n]).flatten().tolist()


@needs_native
@pytest.mark.parametrize(("b", "n", "j", "max_nonzero"), [
    (1, 1, 2, 1),  # one vertex: a masked tail only
    (3, 15, 5, 3),
    (2, 16, 24, 4),  # exactly one full group of 16 vertices
    (5, 37, 24, MAX_SLOTS),  # two groups and a tail; eight weights per vertex at most
    (4, 33, 32, 6),  # the largest table (32 joints)
    (3, 21, 8, 5),  # tables of 8, 9 and 17 joints: the AVX2 variant's 1, 2 and 3 registers
    (2, 23, 9, 5),
    (3, 17, 17, 7),
])
@pytest.mark.parametrize("with_transl", [False, True], ids=["no transl", "transl"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64], ids=["float32", "float64"])
def test_kernel_matches_loops_and_the_pytorch_path(b, n, j, max_nonzero, with_transl, dtype,
                                                   variant):
    if dtype == torch.float64 and not fs._AVAILABLE_F64:
        pytest.skip("the float64 variant needs AVX2 + FMA")
    rotmats, v_posed, rest, parents, weights, transl = problem(
        b * 1000 + n, b, n, j, max_nonzero, with_transl)
    posed, canonical = loop_reference(rotmats, v_posed, rest, parents, weights, transl)

    def cast(x):
        return None if x is None else x.to(dtype)

    args = (cast(rotmats), cast(v_posed), cast(rest), parents, cast(weights))
    with torch.no_grad():
        cache = KernelCache()
        got = articulate(*args, transl=cast(transl), cache=cache)
        plain = articulate(*args, transl=cast(transl))
    assert cache._skinning._entry is not None  # the kernel ran
    assert got.vertices.dtype == dtype
    tol = {"atol": 2e-5, "rtol": 1e-5} if dtype == torch.float32 else {"atol": 1e-12, "rtol": 1e-12}
    for value, expected in ((got.vertices, posed), (got.canonical_vertices, canonical)):
        torch.testing.assert_close(value.double(), expected, **tol)
    tol = {"atol": 1e-5, "rtol": 1e-5} if dtype == torch.float32 else {"atol": 1e-12, "rtol": 1e-12}
    torch.testing.assert_close(got.vertices, plain.vertices, **tol)
    torch.testing.assert_close(got.canonical_vertices, plain.canonical_vertices, **tol)
    assert torch.equal(got.joints, plain.joints)
    assert got.vertices.shape == (b, n, 3) and got.vertices.is_contiguous()
    assert got.canonical_vertices.shape == (b, n, 3) and got.canonical_vertices.is_contiguous()


@needs_native
def test_kernel_declines_where_it_does_not_apply(monkeypatch):
    gen = torch.Generator().manual_seed(4)

    def call_for(j, weights, dtype=torch.float32):
        rot = axis_angle_to_rotmat(torch.randn(2, j, 3, generator=gen)).to(dtype)
        rest = torch.randn(2, j, 3, generator=gen).to(dtype)
        columns, _ = _chain_columns(rot, rest, [-1] + [0] * (j - 1), canonical=True)
        flat = columns.permute(3, 1, 2, 0).reshape(24, j)
        v = torch.randn(2, 3, weights.shape[0], generator=gen).to(dtype)
        w = weights.to(dtype)
        coefficients = torch.randn(2, 6, generator=gen).to(dtype)
        return (flat, v, w, w.sum(-1), rot[:, 0], coefficients)

    few = torch.zeros(20, 6)
    few[:, :4] = 0.25
    ok = call_for(6, few)
    many = torch.zeros(20, 12)
    many[:, :9] = 1 / 9
    wide = torch.zeros(20, 33)
    wide[:, 31:] = 0.5
    assert FusedSkinning().accepts(SkinningInputs(*ok))
    assert FusedSkinning().accepts(
        SkinningInputs(ok[0], ok[1].clone().requires_grad_(), *ok[2:]))
    double = SkinningInputs(*call_for(6, few, torch.float64))
    assert FusedSkinning().accepts(double) == fs._AVAILABLE_F64  # AVX2 + FMA
    assert not FusedSkinning().accepts(SkinningInputs(*call_for(6, few, torch.float16)))
    mixed = (double.flat.float(), *double.tensors()[1:])  # one float32 tensor among float64
    assert not FusedSkinning().accepts(SkinningInputs(*mixed))
    assert not FusedSkinning().accepts(SkinningInputs(*call_for(12, many)))  # 9 > MAX_SLOTS weights
    assert not FusedSkinning().accepts(SkinningInputs(*call_for(33, wide)))  # 33 > 32 joints
    flat, v, w, sums, rotation, coefficients = ok  # shapes that disagree: declined
    with pytest.raises(ValueError, match=r"v_posed \(B, 3, N\).*v_posed \(2, 3, 19\)"):
        FusedSkinning().run(SkinningInputs(flat, v[:, :, :19], w, sums, rotation, coefficients))
    for bad in (
        (flat, v[:, :, :19], w, sums, rotation, coefficients),  # 19 vertices, 20 weights
        (flat, v, w[:, :5], sums, rotation, coefficients),  # 5 joints' weights, 6 joints
        (flat, v, w, sums[:19], rotation, coefficients),
        (flat, v[:1], w, sums, rotation, coefficients),  # batch 1 vs 2
        (flat[:12], v, w, sums, rotation, coefficients),
        (flat, v, w, sums, rotation[:1], coefficients),
        (flat, v, w, sums, rotation, coefficients[:, :3]),
        (flat.view(2, 12, 6), v, w, sums, rotation, coefficients),
    ):
        assert not FusedSkinning().accepts(SkinningInputs(*bad))
    # the public wrapper names the mismatch before either path runs
    with torch.no_grad(), pytest.raises(ValueError, match=r"lbs_weights: expected shape "
                                                          r"\(N=19, J=6\), got \(20, 6\)"):
        articulate(axis_angle_to_rotmat(torch.zeros(2, 6, 3)), v[:, :, :19],
                   torch.zeros(2, 6, 3), [-1] + [0] * 5, w, cache=KernelCache())
    strided = flat.t().contiguous().t()  # the same values, column-major
    torch.testing.assert_close(FusedSkinning().run(SkinningInputs(strided, *ok[1:]))[1],
                               FusedSkinning().run(SkinningInputs(*ok))[1], atol=0, rtol=0)
    monkeypatch.setattr(fs, "capture_active", lambda: True)
    assert not FusedSkinning().accepts(SkinningInputs(*ok))
    monkeypatch.setattr(fs, "capture_active", lambda: False)
    monkeypatch.setattr(fs, "_AVAILABLE", False)
    assert not FusedSkinning().accepts(SkinningInputs(*ok))


@needs_native
@pytest.mark.parametrize("with_transl", [False, True], ids=["no transl", "transl"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64], ids=["float32", "float64"])
def test_gradients_through_the_kernel_are_the_pytorch_paths(with_transl, dtype, variant):
    """First and second order, for every input of articulate (the weights too)."""
    if dtype == torch.float64 and not fs._AVAILABLE_F64:
        pytest.skip("the float64 variant needs AVX2 + FMA")
    rotmats, v_posed, rest, parents, weights, transl = problem(7, 3, 37, 24, 4, with_transl)
    inputs = [x.to(dtype) for x in (rotmats, v_posed, rest, weights)]
    if with_transl:
        inputs.append(transl.to(dtype))
    gen = torch.Generator().manual_seed(8)
    g_posed = torch.randn(3, 37, 3, generator=gen, dtype=dtype)
    g_canonical = torch.randn(3, 37, 3, generator=gen, dtype=dtype)

    def grads(cache, second_order):
        leaves = [x.clone().requires_grad_() for x in inputs]
        tr = leaves[4] if with_transl else None
        out = articulate(leaves[0], leaves[1], leaves[2], parents, leaves[3], transl=tr,
                         cache=cache)
        loss = (out.vertices * g_posed).sum() + (out.canonical_vertices * g_canonical).sum()
        loss = loss + out.joints.square().sum()
        first = torch.autograd.grad(loss, leaves, create_graph=second_order)
        if not second_order:
            return first
        total = sum((g * g).sum() for g in first)
        return first + torch.autograd.grad(total, leaves)

    cache = KernelCache()
    for second_order in (False, True):
        got = grads(cache, second_order)
        expected = grads(None, second_order)
        assert cache._skinning._entry is not None
        atol = 2e-5 if dtype == torch.float32 else 1e-12
        for a, e in zip(got, expected, strict=True):
            scale = float(e.detach().abs().max()) + 1.0
            torch.testing.assert_close(a / scale, e / scale, atol=atol, rtol=0)


def test_environment_variable_turns_the_kernel_off(monkeypatch):
    monkeypatch.setenv("KORNIA_TPOSE_NATIVE", "0")
    assert not native_available()
    assert native_path() == native_path(torch.float64) == "pytorch"


def test_without_the_extension_the_model_runs_the_pytorch_path(monkeypatch):
    """As where no compiler built it: SMPL's forward still runs, on the PyTorch path."""
    monkeypatch.setattr(fs, "_native", None)
    assert not native_available()
    monkeypatch.setattr(fs, "_AVAILABLE", False)
    model = synthetic_smpl()
    pose = torch.randn(2, 24, 3, generator=torch.Generator().manual_seed(5)) * 0.4
    with torch.no_grad():
        plain = model(pose=pose)
    assert model._kernels._skinning._entry is None  # the kernel did not run
    graph = model(pose=pose.clone().requires_grad_())
    assert torch.equal(plain.vertices, graph.vertices.detach())


@needs_native
def test_the_limits_are_the_kernels():
    assert fs._native.MAX_SLOTS == MAX_SLOTS
    assert fs._native.TABLE_JOINTS == fs.MAX_JOINTS


def test_slots_of_bad_weights_are_refused_with_the_argument_named():
    with pytest.raises(ValueError, match="lbs_weights"):
        skinning_slots(torch.ones(2, 3, 4))
    with pytest.raises(TypeError, match="lbs_weights"):
        skinning_slots(torch.ones(2, 3, dtype=torch.int64))


@needs_native
def test_the_native_call_refuses_bad_slot_counts_and_variants():
    with pytest.raises(ValueError, match="K <= 8"):
        fs._native.skin_place(1, 1, 9, *([0] * 10))
    with pytest.raises(ValueError, match="isa"):
        fs._native.skin_place(1, 1, 1, *([0] * 10), 3)
    if fs._AVAILABLE_F64:
        with pytest.raises(ValueError, match="K <= 8"):
            fs._native.skin_place_f64(1, 1, 9, *([0] * 10))


@needs_native
def test_the_path_names_the_variant():
    assert native_path() == native_path(torch.float32) == f"native {fs._native.isa()}"
    assert fs._native.isa() in ("avx2", "avx512")
    assert native_path(torch.float64) == ("native avx2" if fs._AVAILABLE_F64 else "pytorch")
    assert native_path(torch.float16) == "pytorch"


@needs_native
def test_smpl_through_the_kernel_agrees_with_the_pytorch_path(monkeypatch, variant):
    model = synthetic_smpl()
    gen = torch.Generator().manual_seed(3)
    pose = torch.randn(5, 24, 3, generator=gen) * 0.5
    betas = torch.randn(5, 10, generator=gen)
    transl = torch.randn(5, 3, generator=gen)

    def run():
        leaf = pose.clone().requires_grad_()
        out = model(pose=leaf, betas=betas, transl=transl)
        (grad,) = torch.autograd.grad(out.vertices.square().sum(), leaf)
        with torch.no_grad():
            fast = model(pose=pose, betas=betas, transl=transl)
        return out.vertices.detach(), out.canonical_vertices.detach(), grad, fast.vertices

    fused = run()
    slots = model._kernels._skinning._entry[2]
    with torch.inference_mode():
        again = model(pose=pose, betas=betas, transl=transl)
    assert model._kernels._skinning._entry[2] is slots  # kept between calls
    assert torch.equal(again.vertices, fused[3])
    monkeypatch.setattr(fs, "_AVAILABLE", False)
    plain = run()
    for a, b in zip(fused, plain, strict=True):  # float32 rounding, to the values' scale
        scale = float(b.abs().max()) + 1.0
        torch.testing.assert_close(a / scale, b / scale, atol=1e-5, rtol=0)
    monkeypatch.setattr(fs, "_AVAILABLE", True)
    with torch.no_grad():
        model.lbs_weights_t.mul_(1.0)  # an in-place change: the slots are made anew
        model(pose=pose, betas=betas, transl=transl)
    assert model._kernels._skinning._entry[2] is not slots


@needs_native
def test_copies_and_pickles_start_without_slots():
    model = synthetic_smpl()
    pose = torch.zeros(2, 24, 3)
    with torch.no_grad():
        expected = model(pose=pose).vertices
    for clone in (copy.deepcopy(model), pickle.loads(pickle.dumps(model))):
        assert clone._kernels._skinning._entry is None
        with torch.no_grad():
            torch.testing.assert_close(clone(pose=pose).vertices, expected)


def _kernel_outputs(b, dtype, seed=11):
    """The kernel's (canonical, vertices) for a random problem of batch ``b``."""
    rotmats, v_posed, rest, parents, weights, transl = problem(seed, b, 37, 9, 4, True)
    rotmats, v_posed, rest, weights, transl = (
        x.to(dtype) for x in (rotmats, v_posed, rest, weights, transl))
    columns, _ = _chain_columns(rotmats, rest, parents, canonical=True)
    flat = columns.permute(3, 0, 2, 1).reshape(b * 12, -1).contiguous()
    shift = torch.randn(b, 3, generator=torch.Generator().manual_seed(seed), dtype=dtype)
    coefficients = torch.cat([shift, transl], dim=1)
    inputs = SkinningInputs(flat, v_posed, weights, weights.sum(-1), rotmats[:, 0].contiguous(),
                            coefficients)
    fused = FusedSkinning()
    assert fused.accepts(inputs)
    return fused.run(inputs)


@needs_native
@pytest.mark.parametrize("b", [1, 2, 5])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64], ids=["float32", "float64"])
def test_a_team_of_threads_gives_the_calling_threads_values_bit_for_bit(b, dtype, variant,
                                                                         stand_in_team):
    """The kernel shares the batch out through the team entry it is handed.

    A stand-in for ``GOMP_parallel`` runs the kernel's team member on the threads asked
    for, all at once: the values are those of one thread alone, bit for bit, and the
    team asked for has ``min(threads, B)`` threads (none for one element).
    """
    if dtype == torch.float64 and not fs._AVAILABLE_F64:
        pytest.skip("the float64 variant needs AVX2 + FMA")

    stand_in_team.alone()
    alone = _kernel_outputs(b, dtype)
    stand_in_team.use(3)
    shared = _kernel_outputs(b, dtype)
    assert stand_in_team.requested == ([] if b == 1 else [(min(3, b), 0)])
    for got, expected in zip(shared, alone, strict=True):
        assert torch.equal(got, expected)


@needs_native
def test_the_kernel_runs_on_torchs_openmp_team_where_torch_has_one(stand_in_team):
    if not torch.backends.openmp.is_available():
        pytest.skip("torch built without OpenMP: the kernel runs on the calling thread")
    assert parallel.openmp_team() == (openmp_team_entry(), torch.get_num_threads())
    assert openmp_team_entry() != 0  # GOMP_parallel of the runtime torch loaded
    on_team = _kernel_outputs(6, torch.float32)
    stand_in_team.alone()
    alone = _kernel_outputs(6, torch.float32)
    for got, expected in zip(on_team, alone, strict=True):
        assert torch.equal(got, expected)
