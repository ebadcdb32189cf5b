"""The Anny body against the anny package: conversion, interface, conventions, gradients.

The converted file is built once per test session (``anny_cache`` below, shared with
tests/reference/test_anny.py through pytest's base temporary folder); from a cold
anny cache (~/.cache/anny absent) the first construction of anny takes about two
minutes, later ones about a second.
"""

import copy

import numpy as np
import pytest
import torch

from kornia_tpose.body.anny.convert import (
    BLENDER_TO_BODY,
    MEAN_PHENOTYPES,
    PHENOTYPE_LABELS,
    converted_path,
    phenotypes_to_betas,
)
from kornia_tpose.body.anny.joints import H36M17_NAMES, LSP14_NAMES
from kornia_tpose.body.anny.tree import ANNY_JOINT_NAMES, ANNY_PARENTS, JOINT_BONES
from kornia_tpose.body.joints import h36m_to_lsp14
from kornia_tpose.body.smpl import SMPL_JOINT_NAMES
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat, rotmat_to_rot6d
from kornia_tpose.kernels import native_available

pytestmark = pytest.mark.anny

C = torch.as_tensor(BLENDER_TO_BODY)


@pytest.fixture(scope="session")
def anny_model(anny_cache):
    import anny

    return anny.Anny()


@pytest.fixture(scope="session")
def body64(anny_cache):
    from kornia_tpose.body.anny import anny_body

    return anny_body(dtype=torch.float64)


def _mean():
    return torch.tensor([MEAN_PHENOTYPES], dtype=torch.float64)


def test_conversion_file(anny_cache, body64):
    import anny

    path = converted_path(anny.__version__, anny_cache)
    assert path.is_file()
    assert path.stat().st_size < 10e6
    assert body64.num_vertices == 13718 and body64.faces.shape == (27420, 3)
    assert body64.anny_version == anny.__version__


def test_rest_mesh_and_joints_match_anny(anny_model, body64):
    with torch.no_grad():
        out = anny_model(phenotype_kwargs=_mean())
    theirs = out["rest_vertices"][0] @ C.T
    torch.testing.assert_close(body64.v_template, theirs, atol=1e-12, rtol=0)
    index = [anny_model.bone_labels.index(b) for b in JOINT_BONES]
    heads = out["rest_bone_heads"][0, index] @ C.T
    torch.testing.assert_close(body64.joint_template, heads, atol=1e-12, rtol=0)
    torch.testing.assert_close(body64.faces, anny_model.faces)


@pytest.mark.parametrize(("label", "value"), [
    ("gender", 0.85), ("age", 0.9), ("height", 0.2), ("proportions", 0.7)])
def test_shape_space_is_exact_along_linear_phenotypes(anny_model, body64, label, value):
    # Anny's interpolation is linear along these axes from the mean (age: towards old),
    # so the linear shape space must reproduce its rest vertices and joints exactly.
    p = _mean().clone()
    p[0, PHENOTYPE_LABELS.index(label)] = value
    with torch.no_grad():
        theirs = anny_model(phenotype_kwargs=p)
        a_pose = _a_pose(body64, phenotypes_to_betas(p))
        ours = body64(pose=a_pose, pose_type="rotmat", betas=phenotypes_to_betas(p))
    torch.testing.assert_close(
        ours.vertices[0], theirs["rest_vertices"][0] @ C.T, atol=1e-9, rtol=0
    )


def _a_pose(body, betas):
    """The pose ``T_parent T_j^T`` that undoes the T-pose offsets (see anny_lbs)."""
    from kornia_tpose.body.anny.lbs import tpose_rotations
    from kornia_tpose.body.lbs import shaped_joints

    joints = shaped_joints(betas, body.joint_template, body.joint_shapedirs)
    t = tpose_rotations(joints)
    parents = [0, *ANNY_PARENTS[1:]]
    pose = t[:, parents] @ t.transpose(-1, -2)
    pose[:, 0] = torch.eye(3, dtype=t.dtype)
    return pose


def test_convention_a_pose_rotations_give_the_rest_mesh(body64):
    out = body64(pose=_a_pose(body64, torch.zeros(1, 6, dtype=torch.float64)),
                 pose_type="rotmat")
    torch.testing.assert_close(out.vertices[0], body64.v_template, atol=1e-12, rtol=0)
    torch.testing.assert_close(out.joints[0], body64.joint_template, atol=1e-12, rtol=0)


def test_convention_body_frame_and_tpose(body64):
    out = body64(pose=torch.zeros(1, 24, 3, dtype=torch.float64))
    v, j = out.vertices[0], out.joints[0]
    names = {n: i for i, n in enumerate(ANNY_JOINT_NAMES)}
    height = v[:, 1].max() - v[:, 1].min()
    assert 1.5 < height < 2.0  # metres
    assert j[names["head"], 1] > j[names["pelvis"], 1] > j[names["left_ankle"], 1]  # y up
    assert j[names["left_hip"], 0] > 0 > j[names["right_hip"], 0]  # left at +x
    nose = body64.regress_joints(out.vertices, "coco17")[0, 0]
    assert nose[2] > j[names["head"], 2] + 0.05  # the face looks along +z
    for a, b, sign in [("left_shoulder", "left_elbow", 1), ("left_elbow", "left_wrist", 1),
                       ("left_wrist", "left_hand", 1), ("right_shoulder", "right_elbow", -1),
                       ("right_elbow", "right_wrist", -1), ("right_wrist", "right_hand", -1)]:
        d = j[names[b]] - j[names[a]]
        torch.testing.assert_close(d / d.norm(), torch.tensor([sign, 0.0, 0.0]).double())


def test_convention_faces_wind_outwards(body64):
    v = body64(pose=torch.zeros(1, 24, 3, dtype=torch.float64)).vertices[0]
    f = body64.faces
    volume = (v[f[:, 0]] * torch.linalg.cross(v[f[:, 1]], v[f[:, 2]], dim=-1)).sum() / 6
    assert volume > 0.03  # m^3, outward normals (a ~65 kg body is ~0.065 m^3)


def test_interface_matches_smpl(body64):
    from kornia_tpose.body.synthetic import synthetic_smpl

    smpl = synthetic_smpl(dtype=torch.float64)
    pose = 0.2 * torch.randn(2, 24, 3, dtype=torch.float64)
    ours, theirs = body64(pose=pose), smpl(pose=pose)
    for field in ("vertices", "joints", "canonical_vertices", "canonical_joints", "rotmats"):
        a, b = getattr(ours, field), getattr(theirs, field)
        assert a.shape[0] == b.shape[0] and a.shape[2:] == b.shape[2:], field
        if field in ("joints", "canonical_joints", "rotmats"):
            assert a.shape == b.shape, field
    assert ours.betas.shape == (2, body64.num_betas) == (2, 6)
    assert body64.joint_names == list(SMPL_JOINT_NAMES)
    assert body64.faces.dtype == torch.int64 and body64.parents.dtype == torch.int64
    assert body64.parents.tolist() == smpl.parents.tolist()
    assert body64.lbs_weights.shape == (body64.num_vertices, body64.num_joints)
    torch.testing.assert_close(body64.lbs_weights.sum(-1), torch.ones(13718).double())


@pytest.mark.parametrize("layout", ["interleaved", "columns"])
def test_pose_forms_agree(body64, layout):
    aa = 0.5 * torch.randn(3, 24, 3, dtype=torch.float64)
    rotmat = axis_angle_to_rotmat(aa)
    betas = 0.3 * torch.randn(3, 4, dtype=torch.float64)
    transl = torch.randn(3, 3, dtype=torch.float64)
    ref = body64(pose=aa, betas=betas, transl=transl)
    for pose, kind in [(rotmat, "rotmat"), (rotmat_to_rot6d(rotmat, layout=layout), "rot6d"),
                       (aa.reshape(3, 72), "axis_angle")]:
        out = body64(pose=pose, betas=betas, transl=transl, pose_type=kind, rot6d_layout=layout)
        for field in ("vertices", "joints", "canonical_vertices", "canonical_joints"):
            torch.testing.assert_close(getattr(out, field), getattr(ref, field))
    torch.testing.assert_close(ref.betas[:, :4], betas)
    assert (ref.betas[:, 4:] == 0).all()


def test_smplx_keywords_match_the_full_pose(body64):
    aa = 0.5 * torch.randn(2, 24, 3, dtype=torch.float64)
    rotmat = axis_angle_to_rotmat(aa)
    ref = body64(pose=aa)
    for kw, kind in [({"global_orient": aa[:, 0], "body_pose": aa[:, 1:].reshape(2, 69)},
                      "axis_angle"),
                     ({"global_orient": rotmat[:, :1], "body_pose": rotmat[:, 1:]}, "rotmat")]:
        out = body64(**kw, pose_type=kind)
        torch.testing.assert_close(out.vertices, ref.vertices)
        torch.testing.assert_close(out.joints, ref.joints)
    # a missing global_orient is the identity (as in smplx)
    rest_root = aa.clone()
    rest_root[:, 0] = 0
    torch.testing.assert_close(body64(body_pose=aa[:, 1:]).vertices,
                               body64(pose=rest_root).vertices)
    with pytest.raises(ValueError, match="pose"):
        body64(pose=aa, body_pose=aa[:, 1:])


def test_global_orientation_and_translation_are_rigid(body64):
    pose = 0.4 * torch.randn(2, 24, 3, dtype=torch.float64)
    transl = torch.randn(2, 3, dtype=torch.float64)
    out = body64(pose=pose, transl=transl)
    root_r = axis_angle_to_rotmat(pose[:, 0])
    root_j = body64.joint_template[0]
    expected = (out.canonical_vertices - root_j) @ root_r.transpose(-1, -2) + root_j
    torch.testing.assert_close(out.vertices, expected + transl[:, None])
    free = pose.clone()
    free[:, 0] = 0
    torch.testing.assert_close(body64(pose=free).vertices, out.canonical_vertices)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_dtypes_and_devices_agree(body64, device, dtype):
    body = copy.deepcopy(body64).to(device=device, dtype=dtype)
    pose = 0.3 * torch.randn(2, 24, 3, dtype=torch.float64)
    out = body(pose=pose.to(device, dtype))
    ref = body64(pose=pose)
    torch.testing.assert_close(out.vertices.cpu().double(), ref.vertices, atol=1e-5, rtol=0)


@pytest.mark.parametrize("path", ["native", "pytorch"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64], ids=["float32", "float64"])
def test_in_place_edit_of_the_weights_reaches_the_forward(anny_cache, body64, path, dtype,
                                                          monkeypatch):
    """A body whose weights were changed in place is the body built from the changed
    weights, on the native and the PyTorch paths, with and without a graph."""
    import anny

    import kornia_tpose.kernels._native as fs
    from kornia_tpose.body.anny import AnnyBody
    from kornia_tpose.body.anny.convert import load_converted

    if path == "pytorch":
        monkeypatch.setattr(fs, "_AVAILABLE", False)
        monkeypatch.setattr(fs, "_AVAILABLE_F64", False)
    body = copy.deepcopy(body64).to(dtype)
    gen = torch.Generator().manual_seed(4)
    pose = (0.3 * torch.randn(2, 24, 3, generator=gen, dtype=torch.float64)).to(dtype)
    betas = torch.randn(2, body.num_betas, generator=gen, dtype=torch.float64).to(dtype)
    for grad in (False, True):  # the caches now hold what the file's weights give
        with torch.set_grad_enabled(grad):
            body(pose=pose, betas=betas)
    arrays = dict(load_converted(converted_path(anny.__version__, anny_cache)))
    scale = 0.5 + np.random.default_rng(0).random((body.num_vertices, 1))
    arrays["lbs_weights"] = np.asarray(arrays["lbs_weights"]) * scale
    with torch.no_grad():  # rows no longer sum to one
        body.lbs_weights.mul_(torch.as_tensor(scale, dtype=dtype))
    rebuilt = AnnyBody(arrays, dtype=dtype)
    torch.testing.assert_close(body.weight_sums, rebuilt.weight_sums)
    tol = {torch.float32: 1e-5, torch.float64: 1e-12}[dtype]
    for grad in (False, True):
        with torch.set_grad_enabled(grad):
            out = body(pose=pose.clone().requires_grad_(grad), betas=betas)
            exp = rebuilt(pose=pose, betas=betas)
        for a, b in ((out.vertices, exp.vertices), (out.joints, exp.joints)):
            torch.testing.assert_close(a.detach(), b.detach(), atol=tol, rtol=0)


@pytest.mark.skipif(not native_available(), reason="the native skinning kernel is not built")
def test_forward_without_grad_uses_the_native_kernel(body64):
    """Anny (at most 7 weights per vertex) goes through the fused kernel in float32."""
    body = copy.deepcopy(body64).to(torch.float32)
    pose = 0.3 * torch.randn(3, 24, 3, dtype=torch.float64)
    transl = torch.randn(3, 3, dtype=torch.float64)
    with torch.no_grad():
        fast = body(pose=pose.float(), transl=transl.float())
    assert body._kernels._skinning._entry is not None
    graph = body(pose=pose.float().requires_grad_(), transl=transl.float())
    ref = body64(pose=pose, transl=transl)
    for a, b, c in ((fast.vertices, graph.vertices, ref.vertices),
                    (fast.canonical_vertices, graph.canonical_vertices, ref.canonical_vertices)):
        torch.testing.assert_close(a, b.detach(), atol=1e-5, rtol=0)
        torch.testing.assert_close(a.double(), c, atol=1e-5, rtol=0)


def test_bad_inputs_are_named(body64):
    from kornia_tpose.core.check import ShapeError

    with pytest.raises(ShapeError, match="pose"):
        body64(pose=torch.zeros(1, 23, 3, dtype=torch.float64))
    with pytest.raises(ShapeError, match="betas"):
        body64(pose=torch.zeros(1, 24, 3, dtype=torch.float64),
               betas=torch.zeros(1, 7, dtype=torch.float64))
    with pytest.raises(TypeError, match="pose"):
        body64(pose=torch.zeros(1, 24, 3))
    with pytest.raises(KeyError, match="regressor_name"):
        body64.regress_joints(torch.zeros(1, 13718, 3, dtype=torch.float64), "smplx")


def test_gradcheck_and_finite_gradients_at_rest(body64):
    pose = torch.zeros(1, 24, 3, dtype=torch.float64, requires_grad=True)
    betas = torch.zeros(1, 6, dtype=torch.float64, requires_grad=True)
    out = body64(pose=pose, betas=betas)
    (out.vertices.square().sum() + out.joints.sum()).backward()
    assert torch.isfinite(pose.grad).all() and pose.grad.abs().sum() > 0
    assert torch.isfinite(betas.grad).all() and betas.grad.abs().sum() > 0

    def f(p, b):
        o = body64(pose=p, betas=b)
        return o.joints, o.vertices

    p0 = (0.3 * torch.randn(1, 24, 3, dtype=torch.float64)).requires_grad_()
    b0 = (0.2 * torch.randn(1, 6, dtype=torch.float64)).requires_grad_()
    assert torch.autograd.gradcheck(f, (p0, b0), eps=1e-6, atol=1e-6, fast_mode=True)
    rest = (torch.zeros(1, 24, 3, dtype=torch.float64).requires_grad_(), b0)
    assert torch.autograd.gradcheck(f, rest, eps=1e-6, atol=1e-6, fast_mode=True)


def test_uv_atlas_and_part_labels(body64):
    assert body64.uv.min() >= 0 and body64.uv.max() <= 1
    assert body64.uv.shape[0] > body64.num_vertices  # seams split vertices
    atlas = body64.uv_atlas(128)
    assert atlas.face_index.shape == (128, 128)
    covered = atlas.valid.float().mean()
    assert 0.3 < covered < 0.95
    used = atlas.face_index[atlas.valid]
    assert used.min() >= 0 and used.max() < body64.faces.shape[0]
    from kornia_tpose.body.parts import PART_NAMES, part_labels_from_weights

    labels = part_labels_from_weights(body64.lbs_weights)
    assert labels.shape == (body64.num_vertices,)
    assert set(labels.tolist()) == set(range(1, len(PART_NAMES)))  # every part, no background
    out = body64(pose=torch.zeros(1, 24, 3, dtype=torch.float64))
    head = labels == PART_NAMES.index("head")
    left_arm = labels == PART_NAMES.index("left_arm")
    assert out.vertices[0, head, 1].min() > out.vertices[0, ~head, 1].median()
    assert (out.vertices[0, left_arm, 0] > 0.1).float().mean() > 0.95


def test_keypoints_match_anny_regressor(anny_model, body64):
    import anny

    from kornia_tpose.reference.anny import anny_pose_parameters

    rotmats = axis_angle_to_rotmat(0.4 * torch.randn(3, 24, 3, dtype=torch.float64))
    with torch.no_grad():
        ours = body64(pose=rotmats, pose_type="rotmat").vertices
        deltas = anny_pose_parameters(anny_model, body64, rotmats)
        out = anny_model(pose_parameters=deltas, phenotype_kwargs=_mean())
        theirs = anny.KeypointsRegressor.coco(anny_model)(out) @ C.T
    torch.testing.assert_close(body64.regress_joints(ours, "coco17"), theirs[:, :17],
                               atol=1e-9, rtol=0)
    torch.testing.assert_close(body64.regress_joints(ours, "coco23"), theirs,
                               atol=1e-9, rtol=0)


def test_joint_sets(body64):
    pose = 0.3 * torch.randn(8, 24, 3, dtype=torch.float64)
    pose[0] = 0
    betas = 0.5 * torch.rand(8, 6, dtype=torch.float64) - 0.25
    betas[0] = 0
    out = body64(pose=pose, betas=betas)
    smpl24 = body64.regress_joints(out.vertices, "smpl24")
    error = (smpl24 - out.joints).norm(dim=-1)
    assert error[0].max() < 0.005  # T-pose, metres
    assert error.mean() < 0.01
    lsp = body64.regress_joints(out.vertices, "lsp14")
    h36m = body64.regress_joints(out.vertices, "h36m17")
    assert lsp.shape == (8, 14, 3) and h36m.shape == (8, 17, 3)
    index = {n: i for i, n in enumerate(ANNY_JOINT_NAMES)}
    for k, name in enumerate(LSP14_NAMES[:-1]):
        torch.testing.assert_close(lsp[:, k], smpl24[:, index[name]])
    top = int(np.argmax(body64.v_template[:, 1].numpy()))
    torch.testing.assert_close(lsp[:, -1], out.vertices[:, top])
    torch.testing.assert_close(h36m[:, H36M17_NAMES.index("head")], out.vertices[:, top])
    hips = 0.5 * (smpl24[:, index["left_hip"]] + smpl24[:, index["right_hip"]])
    torch.testing.assert_close(h36m[:, H36M17_NAMES.index("pelvis")], hips)
    for k, name in enumerate(H36M17_NAMES):
        if name in index and name not in ("pelvis", "head"):  # H36M: mid-hip, head top
            torch.testing.assert_close(h36m[:, k], smpl24[:, index[name]])
    torch.testing.assert_close(h36m_to_lsp14(h36m), lsp)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_every_output_field_is_contiguous(body64, dtype):
    """float32 goes through the native kernel where it runs, float64 the PyTorch path."""
    body = copy.deepcopy(body64).to(dtype)
    gen = torch.Generator().manual_seed(2)
    pose = (torch.randn(2, 24, 3, generator=gen) * 0.3).to(dtype)
    out = body(pose=pose, transl=torch.randn(2, 3, generator=gen).to(dtype))
    for name in ("vertices", "joints", "canonical_vertices", "canonical_joints", "rotmats",
                 "betas"):
        assert getattr(out, name).is_contiguous(), name
    out = body(pose=torch.eye(3, dtype=dtype).expand(2, 24, 3, 3), pose_type="rotmat",
               betas=torch.zeros(body.num_betas, 2, dtype=dtype).t())
    assert out.rotmats.is_contiguous() and out.betas.is_contiguous()
