"""The geometry under ``torch.autocast``: it runs in its own dtype (kornia_tpose.core.precision).

A network's float16 / bfloat16 outputs go through the body models, the cameras and the
texture maps; the results are those of the same (cast) inputs outside autocast, bit
for bit, and gradients reach the network. Outside autocast the dtype checks are as
strict as before. CPU autocast (bfloat16 and float16) casts the same op lists as CUDA's.
"""

from __future__ import annotations

import re

import pytest
import torch

from kornia_tpose.body.synthetic import synthetic_smpl, write_synthetic_model
from kornia_tpose.core.check import already_checked
from kornia_tpose.core.precision import own_precision
from kornia_tpose.geometry import WeakPerspectiveCamera, weak_perspective_project
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat
from kornia_tpose.losses import texture_consistency_loss
from kornia_tpose.models import PoseRegressor, SmallConvBackbone
from kornia_tpose.texture import TextureMapper

LOW = [pytest.param(torch.bfloat16, id="bfloat16"), pytest.param(torch.float16, id="float16")]
BODY_FIELDS = ("vertices", "joints", "canonical_vertices", "canonical_joints", "rotmats",
               "betas")


@pytest.fixture(scope="module")
def smpl():
    return synthetic_smpl()


@pytest.fixture(scope="module")
def mapper(tmp_path_factory):
    paths = write_synthetic_model(tmp_path_factory.mktemp("synthetic"))
    return TextureMapper.from_obj(paths.obj, 16)


@pytest.fixture(scope="module")
def anny():
    pytest.importorskip("anny")
    from kornia_tpose.body.anny import anny_body, find_converted

    if find_converted() is None:
        pytest.skip("no converted Anny model in the cache")
    return anny_body(progress=False)


def _regressor(num_betas: int) -> PoseRegressor:
    torch.manual_seed(0)
    return PoseRegressor(SmallConvBackbone(width=4, depth=2, feature_dim=16), hidden=32,
                         num_betas=num_betas)


def _assert_same_body(out, ref) -> None:
    for name in BODY_FIELDS:
        got, want = getattr(out, name), getattr(ref, name)
        assert got.dtype == want.dtype, name
        assert torch.equal(got, want), name


def _end_to_end(body, mapper, low: torch.dtype) -> None:
    """Regressor -> body -> camera -> texture maps -> loss -> backward, under autocast."""
    net = _regressor(body.num_betas)
    images = torch.rand(2, 3, 32, 32, generator=torch.Generator().manual_seed(1))
    with torch.autocast("cpu", dtype=low):
        pred = net(images)
        assert pred.rotmats.dtype == low  # what mixed precision gives the geometry
        out = body(pose=pred.rotmats, pose_type="rotmat", betas=pred.betas)
        camera = WeakPerspectiveCamera.from_vector(pred.camera)
        loss = body.faces.new_zeros((), dtype=torch.float32)
        if mapper is not None:
            maps = mapper(images, out.vertices, camera)
            loss = texture_consistency_loss(maps.texture, maps.visibility, torch.tensor([0, 0]))
        loss = loss + camera.project(out.joints).square().mean() + out.vertices.square().mean()
    # The body in its own dtype, equal to its forward of the cast inputs outside autocast.
    ref = body(pose=pred.rotmats.detach().float(), pose_type="rotmat",
               betas=pred.betas.detach().float())
    _assert_same_body(out, ref)
    if mapper is not None:
        camera32 = WeakPerspectiveCamera.from_vector(pred.camera.detach().float())
        ref_maps = mapper(images, ref.vertices, camera32)
        assert maps.texture.dtype == maps.visibility.dtype == torch.float32
        assert torch.equal(maps.texture, ref_maps.texture)
        assert torch.equal(maps.visibility, ref_maps.visibility)
        assert maps.visibility.sum() > 0
    loss.backward()
    grads = [p.grad for p in net.parameters() if p.requires_grad]
    assert all(g is not None and bool(torch.isfinite(g).all()) for g in grads)
    head_grads = [p.grad for p in net.head.parameters()]
    assert any(bool(g.abs().sum() > 0) for g in head_grads)


@pytest.mark.parametrize("low", LOW)
def test_regressor_smpl_texture_maps_and_loss_under_autocast(smpl, mapper, low):
    _end_to_end(smpl, mapper, low)


@pytest.mark.parametrize("low", LOW)
def test_regressor_anny_under_autocast(anny, low):
    _end_to_end(anny, None, low)


@pytest.mark.parametrize("low", LOW)
@pytest.mark.parametrize("pose_type", ["axis_angle", "rot6d", "rotmat", "smplx"])
def test_body_casts_any_floating_input_under_autocast(smpl, low, pose_type):
    g = torch.Generator().manual_seed(0)
    raw = {"axis_angle": 0.3 * torch.randn(2, 24, 3, generator=g),
           "rot6d": torch.randn(2, 24, 6, generator=g),
           "rotmat": axis_angle_to_rotmat(torch.randn(2, 24, 3, generator=g)),
           "smplx": 0.3 * torch.randn(2, 72, generator=g)}[pose_type].to(low)
    if pose_type == "rotmat" and low == torch.bfloat16:
        # Rounded to bfloat16 these are rotations only to bfloat16's tolerance, not to
        # float32's 1e-3: they are checked in their own precision, before the cast.
        r = raw.double()
        assert (r.transpose(-1, -2) @ r - torch.eye(3, dtype=r.dtype)).abs().max() > 1e-3
    betas = torch.randn(2, 10, generator=g).to(low)
    transl = torch.randn(2, 3, generator=g)  # float32 already: mixed dtypes are fine
    pose = raw.clone().requires_grad_()

    def run(p, b, t):
        if pose_type == "smplx":
            return smpl(global_orient=p[:, :3], body_pose=p[:, 3:], betas=b, transl=t)
        return smpl(pose=p, betas=b, transl=t, pose_type=pose_type)

    with torch.autocast("cpu", dtype=low):
        out = run(pose, betas, transl)
    pose32 = raw.float().requires_grad_()
    with already_checked():  # the float32 copy of the low-precision rotations
        ref = run(pose32, betas.float(), transl)
    _assert_same_body(out, ref)
    weights = torch.rand(out.vertices.shape, generator=g)
    (out.vertices * weights).sum().backward()
    (ref.vertices * weights).sum().backward()
    # The gradient reaches the low-precision pose, in its dtype, through the cast.
    assert pose.grad.dtype == low
    assert torch.equal(pose.grad, pose32.grad.to(low))
    assert bool(torch.isfinite(pose.grad).all()) and bool(pose.grad.abs().sum() > 0)


@pytest.mark.parametrize("low", LOW)
def test_float32_inputs_under_autocast_are_the_float32_forward(low):
    body = synthetic_smpl()
    g = torch.Generator().manual_seed(2)
    body.add_joint_regressor("extra", torch.rand(5, body.num_vertices, generator=g))
    pose, betas = 0.3 * torch.randn(3, 24, 3, generator=g), torch.randn(3, 10, generator=g)
    with torch.autocast("cpu", dtype=low):
        out = body(pose=pose, betas=betas)
        joints = body.regress_joints(out.vertices, "extra")
    _assert_same_body(out, body(pose=pose, betas=betas))
    assert joints.dtype == torch.float32
    assert torch.equal(joints, body.regress_joints(out.vertices, "extra"))


def test_outside_autocast_other_dtypes_are_still_refused(smpl, mapper):
    pose = torch.zeros(1, 24, 3, dtype=torch.float16)
    with pytest.raises(TypeError, match=re.escape(
            "pose: expected dtype torch.float32 (the model's; convert the model with "
            ".to(dtype) or the input), got torch.float16")):
        smpl(pose=pose)
    with pytest.raises(TypeError, match="^betas: expected dtype torch.float32"):
        smpl(pose=pose.float(), betas=torch.zeros(1, 10, dtype=torch.bfloat16))
    with pytest.raises(TypeError, match="^body_pose: expected dtype torch.float32"):
        smpl(body_pose=torch.zeros(1, 69, dtype=torch.bfloat16))
    verts = smpl(pose=pose.float()).vertices
    camera = WeakPerspectiveCamera.from_vector(torch.tensor([[0.9, 0.0, 0.0]]).bfloat16())
    with pytest.raises(TypeError, match=re.escape(
            "camera: expected dtype torch.float32 (the vertices'), got torch.bfloat16")):
        mapper(torch.rand(1, 3, 16, 16), verts, camera)
    with pytest.raises(TypeError,
                       match="^points: expected dtype torch.bfloat16, got torch.float32"):
        camera.project(verts)
    # Autocast for another device type changes nothing on the CPU.
    with torch.autocast("cuda", dtype=torch.float16, enabled=torch.cuda.is_available()):
        with pytest.raises(TypeError, match="^pose: expected dtype torch.float32"):
            smpl(pose=pose)


@pytest.mark.parametrize("low", LOW)
def test_camera_projections_run_in_the_points_dtype(low):
    g = torch.Generator().manual_seed(3)
    points = torch.randn(2, 50, 3, generator=g)
    angle = torch.tensor([[0.3, -0.2, 0.1], [0.0, 0.5, 0.2]])
    rotation = axis_angle_to_rotmat(angle).to(low)  # a rotation only to low's tolerance
    scale = torch.tensor([0.9, 1.1]).to(low).requires_grad_()
    translation = torch.tensor([[0.1, 0.0], [0.0, -0.2]]).to(low)
    camera = WeakPerspectiveCamera(scale, translation, rotation)
    with torch.autocast("cpu", dtype=low):
        got = {
            "project": camera.project(points),
            "pixels": camera.project_pixels(points, (32, 48)),
            "screen": camera.to_screen(points, (32, 48)),
            "frame": camera.camera_frame(points),
            "functional": weak_perspective_project(points, scale, translation, rotation),
        }
    with already_checked():  # the float32 copy of a low-precision rotation
        camera32 = WeakPerspectiveCamera(scale.detach().float(), translation.float(),
                                         rotation.float())
        want = {
            "project": camera32.project(points),
            "pixels": camera32.project_pixels(points, (32, 48)),
            "screen": camera32.to_screen(points, (32, 48)),
            "frame": camera32.camera_frame(points),
            "functional": camera32.project(points),
        }
    for name, value in got.items():
        assert value.dtype == torch.float32, name
        assert torch.equal(value, want[name]), name
    got["project"].sum().backward()
    assert scale.grad.dtype == low and bool(torch.isfinite(scale.grad).all())


def test_own_precision_is_inert_outside_autocast_and_on_meta():
    x = torch.ones(2)
    with own_precision(x) as precision:
        assert not precision.active
        half = torch.ones(1, dtype=torch.float16)
        assert precision.cast(half) is half
    with torch.autocast("cpu", dtype=torch.bfloat16):
        with own_precision(torch.ones(1, device="meta")) as precision:
            assert not precision.active
        with own_precision(torch.ones(1, dtype=torch.float64)) as precision:
            assert precision.active and not torch.is_autocast_enabled("cpu")
            assert precision.cast(torch.ones(1)).dtype == torch.float64
            index = torch.ones(1, dtype=torch.long)
            assert precision.cast(index) is index and precision.cast(None) is None
        assert torch.is_autocast_enabled("cpu")  # back on after the block


@pytest.mark.parametrize("low", LOW)
def test_texture_maps_under_autocast_are_those_of_the_cast_inputs(smpl, mapper, low):
    from kornia.geometry.camera import PinholeCamera

    g = torch.Generator().manual_seed(4)
    with torch.no_grad():
        pose = torch.zeros(2, 24, 3)
        pose[:, 0, 0] = 3.14159  # facing the camera
        verts = smpl(pose=pose).vertices
    images = torch.rand(2, 3, 24, 32, generator=g).to(low)
    vector = torch.tensor([[0.9, 0.05, 0.0], [0.8, 0.0, -0.1]]).to(low)
    pinhole = WeakPerspectiveCamera.from_vector(vector.float()).to_pinhole(400.0, (24, 32))

    def pinhole_in(dtype):  # the low-precision values, in dtype
        return PinholeCamera(*(getattr(pinhole, n).to(low).to(dtype)
                               for n in ("intrinsics", "extrinsics", "height", "width")))

    # A camera rotation in low precision is a rotation only to low's tolerance.
    rotation = axis_angle_to_rotmat(torch.tensor([[0.1, 0.2, 0.0], [0.0, -0.1, 0.1]])).to(low)
    with already_checked():  # the float32 copy of the low-precision rotation
        rotated32 = WeakPerspectiveCamera.from_vector(vector.float(), rotation.float())
    cameras = {
        "weak": (WeakPerspectiveCamera.from_vector(vector),
                 WeakPerspectiveCamera.from_vector(vector.float())),
        "rotated": (WeakPerspectiveCamera.from_vector(vector, rotation), rotated32),
        "pinhole": (pinhole_in(low), pinhole_in(torch.float32)),
    }
    # float32 vertices: the images and cameras cast to float32, float32 maps.
    for name, (camera, camera32) in cameras.items():
        with torch.autocast("cpu", dtype=low):
            maps = mapper(images, verts, camera)
            sampled = mapper.sample(images, verts, camera)
        with already_checked():
            ref = mapper(images.float(), verts, camera32)
        assert maps.texture.dtype == maps.visibility.dtype == sampled.dtype == torch.float32
        assert torch.equal(maps.texture, ref.texture), name
        assert torch.equal(maps.visibility, ref.visibility), name
        assert torch.equal(sampled, ref.texture), name
        assert ref.visibility.sum() > 0, name
    # Half-precision vertices: the path of half inputs (computed in float32, cast back).
    weak = cameras["weak"][0]
    with torch.autocast("cpu", dtype=low):
        maps = mapper(images.float(), verts.to(low), weak)
    ref = mapper(images, verts.to(low), weak)
    assert maps.texture.dtype == low
    assert torch.equal(maps.texture, ref.texture)
    assert torch.equal(maps.visibility, ref.visibility)


@pytest.mark.parametrize("low", LOW)
def test_the_low_level_forward_functions_run_in_the_models_dtype(smpl, anny, low):
    """``lbs``, ``articulate`` and ``anny_lbs`` called directly under autocast: the float32
    result of the cast inputs (before, the autocast product inside failed on a dtype the
    caller never passed)."""
    from kornia_tpose.body.anny.lbs import anny_lbs
    from kornia_tpose.body.lbs import articulate, lbs

    g = torch.Generator().manual_seed(3)
    rotmats = axis_angle_to_rotmat(0.3 * torch.randn(2, 24, 3, generator=g))
    low_rotmats, betas = rotmats.to(low), torch.randn(2, 10, generator=g).to(low)
    transl = torch.randn(2, 3, generator=g).to(low)

    def smpl_lbs(r, b, t):
        return lbs(r, b, smpl.blend_dirs, smpl.joint_template, smpl.joint_shapedirs,
                   smpl.parents, smpl.lbs_weights, transl=t)

    v_posed = (smpl.v_template.t() + 0.01 * torch.randn(2, 3, smpl.num_vertices, generator=g))
    low_v_posed = v_posed.to(low)

    def smpl_articulate(r, b, t):
        v = low_v_posed if b.dtype == low else low_v_posed.to(b.dtype)
        return articulate(r, v, smpl.joint_template.expand(2, 24, 3), smpl.parents,
                          smpl.lbs_weights, transl=t)

    def anny_forward(r, b, t):
        k = anny.num_betas
        return anny_lbs(r, b[:, :k], anny.v_template, anny.shapedirs[:k], anny.joint_template,
                        anny.joint_shapedirs[:k], anny.lbs_weights, transl=t)

    for run, dtype in ((smpl_lbs, torch.float32), (smpl_articulate, torch.float32),
                       (anny_forward, anny.v_template.dtype)):
        with torch.autocast("cpu", dtype=low):
            out = run(low_rotmats, betas, transl)
        with already_checked():  # the cast copy of the low-precision rotations
            ref = run(low_rotmats.to(dtype), betas.to(dtype), transl.to(dtype))
        for name in ("vertices", "joints", "canonical_vertices", "canonical_joints"):
            got, want = getattr(out, name), getattr(ref, name)
            assert got.dtype == want.dtype == dtype, name
            assert torch.equal(got, want), name
