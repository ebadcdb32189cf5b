"""Reading regressor outputs: the SPIN and 4D-Humans layouts against the native one, the
cameras against SPIN's and 4D-Humans' own projection formulas, and the errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from kornia_tpose.body.synthetic import synthetic_smpl
from kornia_tpose.models import (
    IEFHead,
    MeanParameters,
    NamedOutputs,
    OutputLayout,
    RegressorOutputError,
    read_regressor_output,
)

B = 3


@pytest.fixture(scope="module")
def body():
    return synthetic_smpl(dtype=torch.float64)


def _case(seed=0):
    """Random rotations (scipy), betas and a paper-convention camera [s, tx, ty]."""
    rng = np.random.default_rng(seed)
    rotvec = rng.normal(size=(B, 24, 3)) * 0.5
    rotvec[:, 0] = Rotation.from_euler("x", (np.pi + rng.normal(size=B) * 0.2)[:, None]).as_rotvec()
    rotmats = Rotation.from_rotvec(rotvec.reshape(-1, 3)).as_matrix().reshape(B, 24, 3, 3)
    betas = rng.normal(size=(B, 10))
    camera = np.stack([rng.uniform(0.6, 1.2, B), rng.normal(size=B) * 0.1,
                       rng.normal(size=B) * 0.1], 1)
    t = lambda x: torch.as_tensor(x, dtype=torch.float64)  # noqa: E731
    return t(rotvec), t(rotmats), t(betas), t(camera)


def _six(rotmats, layout):
    """6D by hand: the first two columns, interleaved (row-major) or one after the other."""
    a, b = rotmats[..., :, 0], rotmats[..., :, 1]
    if layout == "interleaved":
        return torch.stack([a, b], dim=-1).flatten(-2)
    return torch.cat([a, b], dim=-1)


def _spin_camera(camera):
    """SPIN's (and 4D-Humans') vector for a paper camera: [s, tx / s, ty / s]."""
    return torch.cat([camera[:, :1], camera[:, 1:] / camera[:, :1]], 1)


def _outputs(seed=0):
    rotvec, rotmats, betas, camera = _case(seed)
    native = {"rot6d": _six(rotmats, "interleaved"), "betas": betas, "camera": camera}
    spin = {"pred_rotmat": rotmats, "pred_betas": betas, "pred_camera": _spin_camera(camera)}
    four_d = {"pred_smpl_params": {"global_orient": rotmats[:, :1], "body_pose": rotmats[:, 1:],
                                   "betas": betas},
              "pred_cam": _spin_camera(camera), "pred_cam_t": torch.zeros(B, 3)}
    return native, {"spin": (spin, OutputLayout.spin()),
                    "4d-humans": (four_d, OutputLayout.four_d_humans()),
                    "axis_angle": ({"theta": rotvec.reshape(B, 72), "shape": betas,
                                    "cam": camera},
                                   OutputLayout(pose="theta", pose_type="axis_angle",
                                                betas="shape", camera="cam")),
                    "columns": ({"out": {"pose": _six(rotmats, "columns"), "b": betas,
                                         "c": _spin_camera(camera)}},
                                OutputLayout(pose="out.pose", rot6d_layout="columns",
                                             betas="out.b", camera="out.c",
                                             camera_convention="spin"))}


def _mesh_and_keypoints(body, output, layout):
    params = read_regressor_output(output, layout)
    out = body(**params.body_kwargs())
    return out.vertices, params.camera.project(out.joints)


@pytest.mark.parametrize("name", ["spin", "4d-humans", "axis_angle", "columns"])
def test_adapters_give_the_native_vertices_and_keypoints(name, body):
    native, others = _outputs(1)
    output, layout = others[name]
    ref_vertices, ref_keypoints = _mesh_and_keypoints(body, native, OutputLayout.native())
    vertices, keypoints = _mesh_and_keypoints(body, output, layout)
    torch.testing.assert_close(vertices, ref_vertices, rtol=0, atol=1e-10)
    torch.testing.assert_close(keypoints, ref_keypoints, rtol=0, atol=1e-10)


def test_native_keypoints_are_the_papers_camera_on_scipys_rotations(body):
    """The native path itself: the mesh posed with scipy's matrices, x = s X_xy + t."""
    native, _ = _outputs(2)
    _, rotmats, betas, camera = _case(2)
    vertices, keypoints = _mesh_and_keypoints(body, native, None)
    out = body(pose=rotmats, betas=betas, pose_type="rotmat")
    expected = camera[:, None, :1] * out.joints[..., :2] + camera[:, None, 1:]
    torch.testing.assert_close(vertices, out.vertices, rtol=0, atol=1e-10)
    torch.testing.assert_close(keypoints, expected, rtol=0, atol=1e-12)


def _spin_projection(points, cam, focal=5000.0, size=224):
    """SPIN's train step: cam_t = (tx, ty, 2 f / (S s)), perspective projection with the
    camera centre at 0, then pixels / (S / 2): normalised [-1, 1] coordinates."""
    cam_t = torch.stack([cam[:, 1], cam[:, 2], 2 * focal / (size * cam[:, 0])], -1)
    p = points + cam_t[:, None]
    return focal * p[..., :2] / p[..., 2:] / (size / 2)


def _four_d_projection(points, cam, focal=5000.0, size=256):
    """4D-Humans' forward_step: the same cam_t, projected with focal / IMAGE_SIZE (into
    [-0.5, 0.5])."""
    cam_t = torch.stack([cam[:, 1], cam[:, 2], 2 * focal / (size * cam[:, 0])], -1)
    p = points + cam_t[:, None]
    return (focal / size) * p[..., :2] / p[..., 2:]


@pytest.mark.parametrize("name", ["spin", "4d-humans"])
def test_convention_spin_cameras_project_as_spin_and_4d_humans_do(name, body):
    native, others = _outputs(3)
    output, layout = others[name]
    params = read_regressor_output(output, layout)
    cam = output["pred_camera"] if name == "spin" else output["pred_cam"]
    project = _spin_projection if name == "spin" else _four_d_projection
    unit = 1.0 if name == "spin" else 0.5  # 4D-Humans' normalised coordinates are half ours
    # exact on the plane Z = 0 (where the weak-perspective camera is the perspective one)
    flat = torch.randn(B, 50, 3, dtype=torch.float64)
    flat[..., 2] = 0
    torch.testing.assert_close(unit * params.camera.project(flat), project(flat, cam),
                               rtol=0, atol=1e-12)
    # on the body, off the plane: the perspective point is the weak-perspective one
    # scaled by t_z / (t_z + Z), t_z = 2 f / (S s) their depth of the root
    joints = body(**params.body_kwargs()).joints
    size = 224 if name == "spin" else 256
    depth = 2 * 5000.0 / (size * cam[:, 0])
    ratio = depth[:, None, None] / (depth[:, None, None] + joints[..., 2:])
    torch.testing.assert_close(unit * params.camera.project(joints) * ratio,
                               project(joints, cam), rtol=0, atol=1e-12)


def test_read_regressor_output_reads_dataclasses_and_objects(body):
    from kornia_tpose.models import PoseRegressor, SmallConvBackbone

    torch.manual_seed(0)
    model = PoseRegressor(SmallConvBackbone(width=4, depth=2, feature_dim=8), hidden=8).double()
    pred = model(torch.rand(2, 3, 32, 32, dtype=torch.float64))  # a RegressorOutput
    params = read_regressor_output(pred)
    assert params.pose is pred.rot6d and params.betas is pred.betas
    torch.testing.assert_close(params.camera_vector, pred.camera, rtol=0, atol=0)

    class Obj:
        def __init__(self):
            self.pose, self.betas, self.camera = pred.rotmats, pred.betas, pred.camera

    got = read_regressor_output(Obj(), OutputLayout(pose="pose", pose_type="rotmat"))
    torch.testing.assert_close(got.pose, pred.rotmats)


def test_bad_outputs_name_the_field():
    native, others = _outputs(4)
    spin, layout = others["spin"]
    missing = {k: v for k, v in spin.items() if k != "pred_camera"}
    with pytest.raises(RegressorOutputError, match="no field 'pred_camera' for the camera "
                       "\\(OutputLayout.camera='pred_camera'\\); the regressor output is a "
                       "mapping with keys \\['pred_betas', 'pred_rotmat'\\]"):
        read_regressor_output(missing, layout)
    four_d, layout4 = others["4d-humans"]
    nested = dict(four_d, pred_smpl_params={"body_pose": spin["pred_rotmat"][:, 1:],
                                            "betas": spin["pred_betas"]})
    with pytest.raises(RegressorOutputError, match="no field 'global_orient' for the "
                       "global_orient .*; pred_smpl_params is a mapping with keys "
                       "\\['betas', 'body_pose'\\]"):
        read_regressor_output(nested, layout4)
    with pytest.raises(RegressorOutputError, match="'pred_rotmat' \\(the pose, "
                       "pose_type='rotmat'\\) must hold 24 rotations of 3x3.*got shape "
                       "\\(3, 24, 3\\)"):
        read_regressor_output(dict(spin, pred_rotmat=torch.zeros(B, 24, 3)), layout)
    with pytest.raises(RegressorOutputError, match="'pred_smpl_params.body_pose' .* must "
                       "hold 23 rotations"):
        bad = dict(four_d, pred_smpl_params=dict(four_d["pred_smpl_params"],
                                                 body_pose=spin["pred_rotmat"]))
        read_regressor_output(bad, layout4)
    with pytest.raises(RegressorOutputError, match="'pred_camera' \\(the camera\\) must be "
                       "\\(B, 3\\)"):
        read_regressor_output(dict(spin, pred_camera=torch.zeros(B, 4)), layout)
    with pytest.raises(RegressorOutputError, match="'pred_betas' \\(the betas\\) must be "
                       "\\(B, K\\)"):
        read_regressor_output(dict(spin, pred_betas=torch.zeros(B)), layout)
    with pytest.raises(RegressorOutputError, match="'pred_betas' \\(the betas\\) must be a "
                       "floating-point tensor, got a list"):
        read_regressor_output(dict(spin, pred_betas=[0.0] * 10), layout)
    with pytest.raises(RegressorOutputError, match="of dtype torch.int64"):
        read_regressor_output(dict(spin, pred_betas=torch.zeros(B, 10, dtype=torch.long)),
                              layout)
    with pytest.raises(ValueError, match="'pred_betas' has batch size 2, 'pred_rotmat' 3"):
        read_regressor_output(dict(spin, pred_betas=torch.zeros(2, 10)), layout)
    with pytest.raises(RegressorOutputError, match="a single tensor"):
        read_regressor_output(torch.zeros(B, 157))
    with pytest.raises(RegressorOutputError, match="the regressor output is a tuple.*"
                       "NamedOutputs"):
        read_regressor_output((spin["pred_rotmat"],), layout)
    with pytest.raises(TypeError, match="layout: expected an OutputLayout"):
        read_regressor_output(native, "spin")


def test_unknown_representations_and_layouts_are_refused():
    with pytest.raises(ValueError, match="OutputLayout.pose_type"):
        OutputLayout(pose_type="quaternion")
    with pytest.raises(ValueError, match="OutputLayout.rot6d_layout"):
        OutputLayout(rot6d_layout="rows")
    with pytest.raises(ValueError, match="OutputLayout.camera_convention"):
        OutputLayout(camera_convention="opencv")
    with pytest.raises(ValueError, match="OutputLayout.betas: expected a field name"):
        OutputLayout(betas="a..b")
    with pytest.raises(ValueError, match="layout"):
        OutputLayout.named("hmr")
    assert OutputLayout.named("4d-humans") == OutputLayout.four_d_humans()


def test_named_outputs_names_a_tuple():
    class SpinLike(torch.nn.Module):  # SPIN's hmr returns (pred_rotmat, pred_shape, pred_cam)
        def forward(self, x):
            return torch.eye(3).expand(len(x), 24, 3, 3), torch.zeros(len(x), 10), x

    net = NamedOutputs(SpinLike(), ("pred_rotmat", "pred_betas", "pred_camera"))
    params = read_regressor_output(net(torch.tensor([[0.5, 0.2, 0.4]])), OutputLayout.spin())
    torch.testing.assert_close(params.camera_vector, torch.tensor([[0.5, 0.1, 0.2]]))
    with pytest.raises(RegressorOutputError, match="expected a tuple of 2 items"):
        NamedOutputs(SpinLike(), ("a", "b"))(torch.zeros(1, 3))
    with pytest.raises(ValueError, match="names: expected distinct"):
        NamedOutputs(SpinLike(), ("a", "a"))


# ------------------------------------------------------------- mean parameters
def test_mean_parameters_in_every_representation():
    mean = MeanParameters.default()
    flip = Rotation.from_euler("x", math.pi).as_matrix()  # the root turned by pi about x
    expected = np.repeat(np.eye(3)[None], 24, 0)
    expected[0] = flip
    np.testing.assert_allclose(mean.pose("rotmat").numpy(), expected, atol=1e-7)
    for layout in ("interleaved", "columns"):
        np.testing.assert_allclose(mean.pose("rot6d", layout).numpy(),
                                   _six(torch.as_tensor(expected), layout).numpy(), atol=1e-7)
    aa = mean.pose("axis_angle").numpy()
    np.testing.assert_allclose(Rotation.from_rotvec(aa).as_matrix(), expected, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(aa, axis=-1), [math.pi] + [0] * 23, atol=1e-6)
    with pytest.raises(ValueError, match="pose_type"):
        mean.pose("quaternion")


def test_mean_camera_and_vector_in_the_convention_asked():
    mean = MeanParameters(MeanParameters.default().rotmats, torch.zeros(10),
                          torch.tensor([0.8, 0.1, 0.2]))
    torch.testing.assert_close(mean.camera_vector("spin"), torch.tensor([0.8, 0.125, 0.25]))
    torch.testing.assert_close(mean.camera_vector(), torch.tensor([0.8, 0.1, 0.2]))
    vec = mean.vector("rotmat", camera_convention="spin")
    assert vec.shape == (24 * 9 + 10 + 3,)
    torch.testing.assert_close(vec[:216].reshape(24, 3, 3), mean.rotmats)
    torch.testing.assert_close(vec[-3:], torch.tensor([0.8, 0.125, 0.25]))
    head = IEFHead(8, hidden=8, mean=mean, init_gain=0)
    torch.testing.assert_close(head.init_params, mean.vector("rot6d", "interleaved"))
    out = head(torch.zeros(2, 8))  # init_gain 0: exactly the mean
    torch.testing.assert_close(out.camera[0], torch.tensor([0.8, 0.1, 0.2]))


@pytest.mark.parametrize("name", ["spin", "4d-humans"])
def test_adapters_on_the_device(name, device, body):
    native, others = _outputs(6)
    output, layout = others[name]
    moved = {k: ({kk: vv.to(device) for kk, vv in v.items()} if isinstance(v, dict)
                 else v.to(device)) for k, v in output.items()}
    params = read_regressor_output(moved, layout)
    ref = read_regressor_output(output, layout)
    assert params.pose.device.type == device.type
    vertices = body.to(device)(**params.body_kwargs()).vertices.cpu()
    body.to("cpu")
    torch.testing.assert_close(vertices, body(**ref.body_kwargs()).vertices, rtol=0,
                               atol=1e-9)
    torch.testing.assert_close(params.camera_vector.cpu(), ref.camera_vector)


def test_mean_parameters_keep_their_dtype():
    default = MeanParameters.default()
    mean = MeanParameters(default.rotmats.double(), default.betas.double(),
                          torch.tensor([0.7, 0.1, 0.3], dtype=torch.float64))
    vec = mean.vector("axis_angle", camera_convention="spin")
    assert vec.dtype == torch.float64
    torch.testing.assert_close(vec[-3:], torch.tensor([0.7, 0.1 / 0.7, 0.3 / 0.7],
                                                      dtype=torch.float64), rtol=0, atol=1e-15)


@pytest.mark.parametrize("layout", ["interleaved", "columns"])
def test_read_iterations_gives_each_iteration_as_the_final_estimate_decodes_it(layout, body):
    # an IEF output of its own 6D layout (4D-Humans' "columns": R's first two columns
    # one after the other; SPIN's "interleaved": row by row): each iteration must come
    # back as the rotations the body model reads in the final estimate of that vector
    from kornia_tpose.body.pose import pose_to_rotmat
    from kornia_tpose.geometry.rotations import rot6d_to_rotmat
    from kornia_tpose.models import read_iterations
    from kornia_tpose.models.regressor import decode_parameters
    from kornia_tpose.training.prior.adversarial import iteration_samples

    rotations, vectors = [], []
    for seed in range(3):
        _, rotmats, betas, camera = _case(seed)
        rotations.append(rotmats)
        vectors.append(torch.cat([_six(rotmats, layout).reshape(B, -1), betas, camera],
                                 1).requires_grad_())
    last = vectors[-1]
    output = {"pose": last[:, :144], "betas": last[:, 144:154], "camera": last[:, 154:],
              "iterations": vectors}
    read_as = OutputLayout(pose="pose", rot6d_layout=layout)
    params = read_regressor_output(output, read_as)
    its = read_iterations(output, params, 24)
    assert len(its) == 3
    for t, (vector, got) in enumerate(zip(vectors, its, strict=True)):
        final = read_regressor_output({**output, "pose": vector[:, :144]}, read_as)
        want = pose_to_rotmat(final.pose, final.pose_type, 24, rot6d_layout=final.rot6d_layout)
        by_hand = rot6d_to_rotmat(vector[:, :144].reshape(B, 24, 6), layout=layout)
        _, decoded, shapes, cameras = decode_parameters(got, 24, 10)
        torch.testing.assert_close(decoded, want, rtol=0, atol=1e-12, msg=f"iteration {t}")
        torch.testing.assert_close(decoded, by_hand, rtol=0, atol=1e-12)
        torch.testing.assert_close(decoded, rotations[t], rtol=0, atol=1e-12)  # scipy's
        torch.testing.assert_close(shapes, vector[:, 144:154], rtol=0, atol=0)
        torch.testing.assert_close(cameras, vector[:, 154:], rtol=0, atol=0)
    fakes, _ = iteration_samples(its, 24, 10)  # the adversarial prior's decoding
    torch.testing.assert_close(fakes, torch.cat([r[:, 1:] for r in rotations]), rtol=0,
                               atol=1e-12)
    its[0].sum().backward()  # the gradient reaches the output's own vector
    assert vectors[0].grad is not None and float(vectors[0].grad.abs().sum()) > 0
