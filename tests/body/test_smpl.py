"""The SMPL layer against the smplx package, on the synthetic model's files."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from kornia_tpose.body.smpl import SMPL, SMPL_JOINT_NAMES
from kornia_tpose.body.synthetic import synthetic_smpl
from kornia_tpose.core.check import ShapeError

smplx = pytest.importorskip("smplx")
TOL = {torch.float32: 1e-5, torch.float64: 1e-9}


# smplx appends joints at SMPL's vertex ids (which the synthetic mesh lacks); only its
# first 24 joints (the kinematic tree's) are compared.
_EXTRA = {"vertex_ids": dict.fromkeys(["nose", "reye", "leye", "rear", "lear"], 0),
          "use_hands": False, "use_feet_keypoints": False}


def _smplx_model(fmt, files, dtype):
    if fmt == "pkl":  # smplx's own pickle.load (needs the fake_chumpy fixture)
        return smplx.SMPL(model_path=str(files.pkl), dtype=dtype, **_EXTRA)
    from smplx.utils import Struct

    data = dict(np.load(files.npz))
    return smplx.SMPL(model_path=str(files.npz), data_struct=Struct(**data), dtype=dtype,
                      **_EXTRA)


def _random_case(seed, batch, dtype, num_betas=10, scale=1.0):
    rng = np.random.default_rng(seed)
    axis_angle = rng.normal(size=(batch, 24, 3)) * 0.6 * scale
    rotmats = Rotation.from_rotvec(axis_angle.reshape(-1, 3)).as_matrix().reshape(batch, 24, 3, 3)
    betas = rng.normal(size=(batch, num_betas)) * 1.5
    transl = rng.normal(size=(batch, 3))
    as_t = lambda x: torch.as_tensor(x, dtype=dtype)  # noqa: E731
    return as_t(axis_angle), as_t(rotmats), as_t(betas), as_t(transl)


def _our_pose(pose_type, axis_angle, rotmats):
    """The pose in each input form, built by hand (not with the library's converters)."""
    if pose_type == "axis_angle":
        return axis_angle, {}
    if pose_type == "rotmat":
        return rotmats, {}
    a, b = rotmats[..., :, 0], rotmats[..., :, 1]
    if pose_type == "rot6d_interleaved":
        six = torch.stack([a, b], dim=-1).reshape(*rotmats.shape[:-2], 6)
        return six, {"pose_type": "rot6d", "rot6d_layout": "interleaved"}
    six = torch.cat([a, b], dim=-1)
    return six, {"pose_type": "rot6d", "rot6d_layout": "columns"}


POSE_TYPES = ["axis_angle", "rotmat", "rot6d_interleaved", "rot6d_columns"]


@pytest.mark.parametrize("fmt", ["pkl", "npz"])
@pytest.mark.parametrize("pose_type", POSE_TYPES)
def test_matches_smplx(fmt, pose_type, dtype, model_files, fake_chumpy):
    ours = SMPL.from_file(getattr(model_files, fmt), dtype=dtype)
    ref = _smplx_model(fmt, model_files, dtype)
    axis_angle, rotmats, betas, transl = _random_case(7, 5, dtype)
    pose, kwargs = _our_pose(pose_type, axis_angle, rotmats)
    if pose_type in ("rotmat", "rot6d_interleaved", "rot6d_columns"):
        kwargs.setdefault("pose_type", "rotmat")
    out = ours(pose=pose, betas=betas, transl=transl, **kwargs)
    exp = ref(global_orient=rotmats[:, :1], body_pose=rotmats[:, 1:], betas=betas,
              transl=transl, pose2rot=False)
    assert (out.vertices - exp.vertices).abs().max().item() <= TOL[dtype]
    assert (out.joints - exp.joints[:, :24]).abs().max().item() <= TOL[dtype]
    assert torch.allclose(out.rotmats, rotmats, atol=10 * TOL[dtype])


def test_repeated_calls_match_smplx(model_files):
    """Float32 on the CPU, the blend-shape product uses a kept pack of the model matrix
    (:func:`~kornia_tpose.kernels.blend_path`: native panels from the first call, or an
    MKL pack from the second call with a batch size on): the same values to smplx."""
    from kornia_tpose.kernels import blend_path

    ours = SMPL.from_file(model_files.npz)
    ref = _smplx_model("npz", model_files, torch.float32)
    for seed in range(3):
        axis_angle, rotmats, betas, transl = _random_case(seed, 8, torch.float32)
        out = ours(pose=axis_angle, betas=betas, transl=transl)
        exp = ref(global_orient=rotmats[:, :1], body_pose=rotmats[:, 1:], betas=betas,
                  transl=transl, pose2rot=False)
        assert (out.vertices - exp.vertices).abs().max().item() <= TOL[torch.float32]
        assert (out.joints - exp.joints[:, :24]).abs().max().item() <= TOL[torch.float32]
    packs = ours._kernels._packs
    assert (packs._panels is not None) == (blend_path() == "native avx2 panels")
    assert list(packs._packs) == ([8] if blend_path() == "mkl packs" else [])
    import copy

    clone = copy.deepcopy(ours)  # packs are not copied; the copy makes its own
    for _ in range(2):
        torch.testing.assert_close(clone(pose=axis_angle, betas=betas).vertices,
                                   ours(pose=axis_angle, betas=betas).vertices, rtol=0, atol=0)


def test_canonical_matches_smplx_without_global_orientation(dtype, model_files):
    ours = SMPL.from_file(model_files.npz, dtype=dtype)
    ref = _smplx_model("npz", model_files, dtype)
    _, rotmats, betas, transl = _random_case(3, 4, dtype)
    out = ours(pose=rotmats, betas=betas, transl=transl, pose_type="rotmat")
    eye = torch.eye(3, dtype=dtype).expand(4, 1, 3, 3)
    exp = ref(global_orient=eye, body_pose=rotmats[:, 1:], betas=betas, pose2rot=False)
    assert (out.canonical_vertices - exp.vertices).abs().max().item() <= TOL[dtype]
    assert (out.canonical_joints - exp.joints[:, :24]).abs().max().item() <= TOL[dtype]


@pytest.mark.parametrize("edit", ["mul_", "copy_"])
@pytest.mark.parametrize("path", ["native", "pytorch"])
def test_in_place_edit_of_the_weights_reaches_the_forward(path, edit, dtype, model_files,
                                                          monkeypatch):
    """After the weights are changed in place (a user normalising or fine-tuning them),
    the forward is smplx's with the same edit, on the native and the PyTorch paths, with
    and without a graph: nothing derived from the old weights (their row sums included)
    is kept."""
    import kornia_tpose.kernels._native as fs

    if path == "pytorch":
        monkeypatch.setattr(fs, "_AVAILABLE", False)
        monkeypatch.setattr(fs, "_AVAILABLE_F64", False)
    ours = SMPL.from_file(model_files.npz, dtype=dtype)
    ref = _smplx_model("npz", model_files, dtype)
    axis_angle, rotmats, betas, transl = _random_case(5, 4, dtype)
    for grad in (False, True):  # the caches now hold what the file's weights give
        with torch.set_grad_enabled(grad):
            ours(pose=axis_angle, betas=betas, transl=transl)
    gen = torch.Generator().manual_seed(0)
    scale = (0.5 + torch.rand(ours.num_vertices, 1, generator=gen)).to(dtype)
    with torch.no_grad():  # rows no longer sum to one
        if edit == "mul_":
            ours.lbs_weights.mul_(scale)  # through the public (N, J) view
        else:
            ours.lbs_weights_t.copy_((ours.lbs_weights * scale).t())
        ref.lbs_weights.mul_(scale)
    torch.testing.assert_close(ours.weight_sums, ref.lbs_weights.sum(-1), rtol=0, atol=1e-6)
    exp = ref(global_orient=rotmats[:, :1], body_pose=rotmats[:, 1:], betas=betas,
              transl=transl, pose2rot=False)
    for grad in (False, True):
        with torch.set_grad_enabled(grad):
            out = ours(pose=axis_angle.clone().requires_grad_(grad), betas=betas, transl=transl)
        if path == "native" and not grad and fs._AVAILABLE and (
                dtype == torch.float32 or fs._AVAILABLE_F64):
            assert ours._kernels._skinning._entry is not None  # the kernel ran
        assert (out.vertices - exp.vertices).abs().max().item() <= TOL[dtype]
        assert (out.joints - exp.joints[:, :24]).abs().max().item() <= TOL[dtype]


@pytest.mark.parametrize("num_betas", [1, 4, 10])
def test_fewer_betas_are_zero_padded(num_betas, device, model_files):
    ours = SMPL.from_file(model_files.npz, dtype=torch.float64).to(device)
    ref = _smplx_model("npz", model_files, torch.float64)
    _, rotmats, betas, _ = _random_case(11, 3, torch.float64)
    betas = betas.clone()
    betas[:, num_betas:] = 0
    out = ours(pose=rotmats.to(device), betas=betas[:, :num_betas].to(device), pose_type="rotmat")
    exp = ref(global_orient=rotmats[:, :1], body_pose=rotmats[:, 1:], betas=betas,
              pose2rot=False)
    assert (out.vertices.cpu() - exp.vertices).abs().max().item() <= 1e-9
    assert out.betas.shape == (3, 10) and torch.equal(out.betas.cpu(), betas)


def test_num_betas_truncates_the_shape_space(tmp_path):
    from kornia_tpose.body.synthetic import write_synthetic_model

    files = write_synthetic_model(tmp_path, gender="female", num_betas=16)
    full = SMPL.from_file(files.npz, dtype=torch.float64)
    four = SMPL.from_file(files.pkl, num_betas=4, dtype=torch.float64)
    assert full.num_betas == 16 and four.num_betas == 4
    betas = torch.randn(2, 16, dtype=torch.float64)
    betas[:, 4:] = 0
    pose = torch.randn(2, 24, 3, dtype=torch.float64) * 0.3
    a = full(pose=pose, betas=betas).vertices
    b = four(pose=pose, betas=betas[:, :4]).vertices
    assert torch.allclose(a, b, atol=1e-12)


@pytest.mark.parametrize("batch", [0, 1, 3])
def test_batch_sizes_dtypes_devices(batch, device, dtype):
    model = synthetic_smpl(dtype=dtype, device=device)
    pose = torch.randn(batch, 24, 3, dtype=dtype, device=device) * 0.5
    out = model(pose=pose, betas=torch.randn(batch, 10, dtype=dtype, device=device))
    n = model.num_vertices
    assert out.vertices.shape == (batch, n, 3) and out.joints.shape == (batch, 24, 3)
    assert out.canonical_vertices.shape == (batch, n, 3)
    assert out.rotmats.shape == (batch, 24, 3, 3) and out.betas.shape == (batch, 10)
    assert out.vertices.dtype == dtype and out.vertices.device.type == torch.device(device).type
    assert torch.isfinite(out.vertices).all()


@pytest.mark.parametrize("pose_type", ["axis_angle", "rotmat", "rot6d"])
def test_finite_gradients_at_rest_pose(pose_type, dtype):
    model = synthetic_smpl(dtype=dtype)
    rest = {
        "axis_angle": torch.zeros(2, 24, 3, dtype=dtype),
        "rotmat": torch.eye(3, dtype=dtype).repeat(2, 24, 1, 1),
        "rot6d": torch.tensor([1.0, 0, 0, 1, 0, 0], dtype=dtype).repeat(2, 24, 1),
    }[pose_type]
    pose = rest.clone().requires_grad_(True)
    betas = torch.zeros(2, 10, dtype=dtype, requires_grad=True)
    transl = torch.zeros(2, 3, dtype=dtype, requires_grad=True)
    out = model(pose=pose, betas=betas, transl=transl, pose_type=pose_type)
    weights = torch.randn_like(out.vertices)
    loss = (out.vertices * weights).sum() + out.joints.square().sum()
    loss = loss + out.canonical_vertices.sum()
    loss.backward()
    for grad in (pose.grad, betas.grad, transl.grad):
        assert grad is not None and torch.isfinite(grad).all()
    assert pose.grad.abs().sum() > 0


def test_gradcheck_through_the_layer():
    # A small model in float64: 12 vertices, 4 joints (chain 0-1-2 and 0-3), 3 betas.
    rng = np.random.default_rng(0)
    n, j = 12, 4
    w = rng.random((n, j)) ** 3
    model = SMPL(
        v_template=rng.normal(size=(n, 3)), shapedirs=rng.normal(size=(n, 3, 3)) * 0.1,
        posedirs=rng.normal(size=(n, 3, (j - 1) * 9)) * 0.1,
        j_regressor=rng.random((j, n)) / n, lbs_weights=w / w.sum(1, keepdims=True),
        faces=[[0, 1, 2]], parents=[-1, 0, 1, 0], dtype=torch.float64,
    )
    pose = torch.randn(1, j, 3, dtype=torch.float64, requires_grad=True)
    betas = torch.randn(1, 3, dtype=torch.float64, requires_grad=True)
    transl = torch.randn(1, 3, dtype=torch.float64, requires_grad=True)

    def f(pose, betas, transl):
        out = model(pose=pose, betas=betas, transl=transl)
        return out.vertices, out.joints, out.canonical_vertices

    assert torch.autograd.gradcheck(f, (pose, betas, transl))
    rot6d = torch.randn(1, j, 6, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(
        lambda r: model(pose=r, pose_type="rot6d", rot6d_layout="columns").vertices, (rot6d,)
    )


def test_regress_joints_with_registered_regressor(device, tmp_path):
    model = synthetic_smpl(device=device)
    matrix = np.random.default_rng(1).random((17, model.num_vertices))
    matrix /= matrix.sum(1, keepdims=True)
    np.save(tmp_path / "h36m.npy", matrix)
    model.add_joint_regressor("h36m17", tmp_path / "h36m.npy")
    model.add_joint_regressor("copy", torch.as_tensor(matrix))
    assert model.joint_regressor_names == ["h36m17", "copy"]
    out = model(pose=torch.randn(2, 24, 3, device=device) * 0.4)
    got = model.regress_joints(out.vertices, "h36m17")
    expected = np.einsum("kn,bnc->bkc", matrix, out.vertices.cpu().double().numpy())
    assert got.shape == (2, 17, 3)
    assert np.abs(got.cpu().double().numpy() - expected).max() < 1e-5
    with pytest.raises(KeyError, match="regressor_name"):
        model.regress_joints(out.vertices, "lsp")
    with pytest.raises(ShapeError, match="regressor 'bad'"):
        model.add_joint_regressor("bad", np.zeros((17, 5)))
    with pytest.raises(ShapeError, match="vertices"):
        model.regress_joints(out.vertices[:, :10], "h36m17")


def test_bad_inputs_name_the_argument():
    model = synthetic_smpl()
    pose = torch.zeros(2, 24, 3)
    with pytest.raises(ShapeError, match=r"pose.*\(B, 24, 3\).*\(2, 23, 3\)"):
        model(pose=torch.zeros(2, 23, 3))
    with pytest.raises(ShapeError, match=r"pose \(pose_type='rotmat'\)"):
        model(pose=pose, pose_type="rotmat")
    with pytest.raises(ShapeError, match=r"betas.*K<=10.*\(2, 11\)"):
        model(pose=pose, betas=torch.zeros(2, 11))
    with pytest.raises(ShapeError, match=r"betas.*B=2"):
        model(pose=pose, betas=torch.zeros(3, 10))
    with pytest.raises(ShapeError, match=r"transl.*\(B=2, 3\)"):
        model(pose=pose, transl=torch.zeros(2, 2))
    with pytest.raises(TypeError, match=r"pose: expected dtype torch.float32"):
        model(pose=pose.double())
    with pytest.raises(TypeError, match=r"betas: expected a floating-point tensor"):
        model(pose=pose, betas=torch.zeros(2, 10, dtype=torch.int64))
    with pytest.raises(TypeError, match=r"pose: expected a torch.Tensor"):
        model(pose=np.zeros((2, 24, 3), dtype=np.float32))
    with pytest.raises(ValueError, match=r"pose_type: expected one of"):
        model(pose=pose, pose_type="quaternion")
    with pytest.raises(ValueError, match=r"transl: expected a tensor on cpu"):
        model(pose=pose, transl=torch.zeros(2, 3, device="meta"))
    with pytest.raises(TypeError):
        model(pose)  # keyword-only
    with pytest.raises(TypeError):
        model(pose=pose, bettas=torch.zeros(2, 10))  # a typo raises


def test_convention_canonical_is_posed_without_root_and_translation():
    model = synthetic_smpl(dtype=torch.float64)
    _, rotmats, betas, transl = _random_case(5, 3, torch.float64)
    out = model(pose=rotmats, betas=betas, transl=transl, pose_type="rotmat")
    no_root = rotmats.clone()
    no_root[:, 0] = torch.eye(3, dtype=torch.float64)
    plain = model(pose=no_root, betas=betas, pose_type="rotmat")
    assert torch.allclose(out.canonical_vertices, plain.vertices, atol=1e-12)
    assert torch.allclose(out.canonical_joints, plain.joints, atol=1e-12)
    # posed = R0 (canonical - J0) + J0 + t, J0 the (unmoved) root joint.
    root = plain.joints[:, :1]
    expected = (plain.vertices - root) @ rotmats[:, 0].transpose(1, 2) + root + transl[:, None]
    # (exact up to the rounding of the weights, whose rows sum to 1 within 1e-7)
    assert torch.allclose(out.vertices, expected, atol=1e-6)
    assert torch.allclose(out.canonical_joints[:, 0], model.joint_template[0].expand(3, 3)
                          + (betas @ model.joint_shapedirs)[:, :3], atol=1e-12)


def test_convention_joint_order_and_body_frame():
    model = synthetic_smpl()
    assert model.joint_names == list(SMPL_JOINT_NAMES) and len(model.joint_names) == 24
    assert model.parents.tolist()[:4] == [-1, 0, 0, 0] and model.parents.dtype == torch.int64
    j = {name: p for name, p in zip(SMPL_JOINT_NAMES, model(pose=torch.zeros(1, 24, 3)).joints[0])}
    # y up: head above neck above pelvis above knees above ankles.
    ys = [j[n][1] for n in ("head", "neck", "pelvis", "left_knee", "left_ankle")]
    assert all(a > b for a, b in zip(ys, ys[1:]))
    # left side at +x; T-pose: the arms are horizontal, wrists far out.
    assert j["left_hip"][0] > 0 > j["right_hip"][0] and j["left_wrist"][0] > 0.5
    assert abs(j["left_wrist"][1] - j["left_shoulder"][1]) < 0.02
    # the body faces +z: the toes and the nose point to +z.
    assert j["left_foot"][2] > j["left_ankle"][2] + 0.05
    v = model.v_template
    head = v[v[:, 1] > j["neck"][1] + 0.05]
    assert head[:, 2].max() > -head[:, 2].min() + 0.01
    # a positive rotation about x at the left knee moves the left ankle backwards (-z)
    pose = torch.zeros(1, 24, 3)
    pose[0, 4, 0] = 1.0
    bent = model(pose=pose).joints[0]
    assert bent[7][2] < j["left_ankle"][2] - 0.2


def test_convention_faces_counter_clockwise_outward():
    trimesh = pytest.importorskip("trimesh")
    model = synthetic_smpl()
    assert model.faces.dtype == torch.int64 and model.faces.shape[1] == 3
    mesh = trimesh.Trimesh(model.v_template.numpy(), model.faces.numpy(), process=False)
    assert mesh.is_winding_consistent
    assert mesh.volume > 0.03  # outward normals give a positive volume (a ~60 litre body)


def test_faces_out_of_range_are_refused_naming_faces():
    from kornia_tpose.body.synthetic import synthetic_smpl_arrays

    arrays = dict(synthetic_smpl_arrays())
    faces = np.array(arrays["f"], dtype=np.int64)
    faces[3, 1] = len(arrays["v_template"])  # one past the last vertex
    arrays["f"] = faces
    with pytest.raises(ValueError, match=r"faces: .*vertex indices"):
        SMPL.from_arrays(arrays)


def test_shapedirs_and_posedirs_have_the_constructor_layout_and_round_trip():
    """The properties return the arguments' (N, 3, K) and (N, 3, P) layouts: smplx's for
    shapedirs, the official files' for posedirs (smplx's posedirs buffer is (P, 3N))."""
    model = synthetic_smpl(dtype=torch.float64)
    n, k, p = model.num_vertices, model.num_betas, 9 * (model.num_joints - 1)
    assert model.shapedirs.shape == (n, 3, k) and model.posedirs.shape == (n, 3, p)
    rebuilt = SMPL(v_template=model.v_template, shapedirs=model.shapedirs,
                   posedirs=model.posedirs, j_regressor=model.j_regressor,
                   lbs_weights=model.lbs_weights, faces=model.faces, parents=model.parents,
                   dtype=torch.float64)
    assert torch.equal(rebuilt.blend_dirs, model.blend_dirs)
    assert torch.equal(rebuilt.shapedirs, model.shapedirs)
    assert torch.equal(rebuilt.posedirs, model.posedirs)
    gen = torch.Generator().manual_seed(0)
    pose = torch.randn(2, 24, 3, generator=gen, dtype=torch.float64) * 0.3
    betas = torch.randn(2, k, generator=gen, dtype=torch.float64)
    assert torch.equal(rebuilt(pose=pose, betas=betas).vertices,
                       model(pose=pose, betas=betas).vertices)
    ref = smplx.SMPL(model_path="", data_struct=__import__("smplx.utils").utils.Struct(
        v_template=model.v_template.numpy(), shapedirs=model.shapedirs.numpy(),
        posedirs=model.posedirs.numpy(), J_regressor=model.j_regressor.numpy(),
        weights=model.lbs_weights.numpy(), f=model.faces.numpy(),
        kintree_table=np.stack([model.parents.numpy(), np.arange(24)])),
        dtype=torch.float64, num_betas=k, **_EXTRA)
    torch.testing.assert_close(ref.shapedirs, model.shapedirs, atol=0, rtol=0)
    torch.testing.assert_close(ref.posedirs, model.posedirs.reshape(3 * n, p).t(), atol=0,
                               rtol=0)


def test_every_output_field_is_contiguous():
    model = synthetic_smpl()
    gen = torch.Generator().manual_seed(1)
    for grad in (False, True):
        pose = (torch.randn(3, 24, 3, generator=gen) * 0.3).requires_grad_(grad)
        out = model(pose=pose, transl=torch.randn(3, 3, generator=gen))
        for name in ("vertices", "joints", "canonical_vertices", "canonical_joints",
                     "rotmats", "betas"):
            assert getattr(out, name).is_contiguous(), name
    # inputs that are not: expanded rotation matrices, transposed betas
    out = model(pose=torch.eye(3).expand(2, 24, 3, 3), pose_type="rotmat",
                betas=torch.randn(10, 2, generator=gen).t())
    assert out.rotmats.is_contiguous() and out.betas.is_contiguous()


@pytest.mark.parametrize("options, error, match", [
    (dict(num_betas=True), TypeError, r"^num_betas: expected an int or None, got True$"),
    (dict(num_betas=2.0), TypeError, r"^num_betas: expected an int or None, got 2.0$"),
    (dict(dtype=torch.int64), TypeError, r"^dtype: expected a floating-point torch dtype"),
    (dict(dtype="float32"), TypeError, r"^dtype: expected a floating-point torch dtype"),
])
def test_from_file_names_bad_options(model_files, options, error, match):
    # an integer model was built without a word (and failed at the first forward)
    with pytest.raises(error, match=match):
        SMPL.from_file(model_files.npz, **options)


def test_a_state_dict_holding_the_old_weight_sums_loads(model_files):
    # Earlier versions kept the skinning weights' row sums as a buffer; they are now
    # derived from the weights. Such a state_dict loads strictly, and the sums (and the
    # forward) follow the loaded weights, not the stale row sums it carries.
    source = SMPL.from_file(model_files.npz, dtype=torch.float64)
    state = source.state_dict()
    assert "weight_sums" not in state
    scale = 0.5 + torch.rand(source.num_vertices, 1, generator=torch.Generator().manual_seed(0),
                             dtype=torch.float64)
    state["lbs_weights_t"] = (source.lbs_weights * scale).t().contiguous()
    state["weight_sums"] = torch.full((source.num_vertices,), 7.0, dtype=torch.float64)
    target = SMPL.from_file(model_files.npz, dtype=torch.float64)
    target.load_state_dict(state)  # strict
    torch.testing.assert_close(target.weight_sums, (source.lbs_weights * scale).sum(-1),
                               rtol=0, atol=1e-12)
    with pytest.raises(RuntimeError, match="Unexpected key"):  # other keys stay strict
        target.load_state_dict({**state, "not_a_buffer": torch.zeros(1)})
