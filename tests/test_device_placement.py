"""The public pipelines on a simulated accelerator: no device mix, no CPU generator.

CI has no GPU. ``tests/simulated_device.py`` simulates one on the CPU with CUDA's
placement rules (real values; see its docstring for what it cannot simulate): every
pipeline below runs inside :class:`SimulatedDevice` and fails, as it would on CUDA, at
the first op that mixes a device tensor with a CPU one or draws device numbers from a
CPU ``torch.Generator``. Sizes are tiny: the whole file takes well under a minute on one
thread. The first tests check the simulation itself (that it can fail).
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch

from kornia_tpose.body.synthetic import synthetic_smpl, write_synthetic_model
from kornia_tpose.geometry import WeakPerspectiveCamera
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat
from kornia_tpose.losses.composite import LossWeights
from tests.simulated_device import DeviceMixError, SimulatedDevice, is_simulated

DEV = SimulatedDevice.device


@pytest.fixture(scope="module")
def smpl_paths(tmp_path_factory):
    return write_synthetic_model(tmp_path_factory.mktemp("synthetic_smpl"))


@pytest.fixture
def sim():
    with SimulatedDevice() as mode:
        yield mode


def _on_device(*tensors) -> bool:
    return all(is_simulated(t) for t in tensors)


def _posed_vertices(body, b=2):
    pose = torch.zeros(b, 24, 3, device=DEV)
    pose[:, 0, 0] = math.pi
    pose[1:, 1, 0] = 0.3
    return body(pose=pose.requires_grad_()).vertices


def _camera(b, dtype=torch.float32):
    vector = torch.tensor([[0.9, 0.0, 0.0], [0.9, 0.02, 0.0]] * (b // 2), device=DEV,
                          dtype=dtype)
    return WeakPerspectiveCamera.from_vector(vector)


# The simulation itself ------------------------------------------------------------------


def test_the_simulation_refuses_what_cuda_refuses(sim):
    x = torch.rand(3, 2, device=DEV)
    assert is_simulated(x) and x.device.type != "cpu" and not x.is_meta
    with pytest.raises(DeviceMixError, match="mixed with CPU"):
        x + torch.rand(3, 2)
    with pytest.raises(DeviceMixError, match="mixed with CPU"):
        torch.cat([x, torch.zeros(1, 2)])
    with pytest.raises(DeviceMixError, match="mixed with CPU"):
        torch.stack([x[0, 0], torch.tensor(1.0)])  # 0-dim CPU: refused by stack/cat
    with pytest.raises(DeviceMixError, match="Generator"):
        torch.rand(3, device=DEV, generator=torch.Generator().manual_seed(0))
    with pytest.raises(DeviceMixError, match="Generator"):
        x.uniform_(generator=torch.Generator().manual_seed(0))
    with pytest.raises(TypeError, match="numpy"):
        x.numpy()


def test_the_simulation_allows_what_cuda_allows(sim):
    values = torch.rand(3, 2)

    def run(device):
        x = values.to(device).requires_grad_()
        y = x * torch.tensor(2.0) + 1.0  # a 0-dim CPU tensor in an element-wise op
        index = torch.tensor([2, 0])  # CPU indices of advanced indexing
        z = y[index] + x[[0, 1]] + torch.tensor([[1.0, 2.0]], device=device)
        z.square().sum().backward()
        return y, z, x.grad

    on_device, on_cpu = run(DEV), run("cpu")
    assert _on_device(*on_device) and not any(map(is_simulated, on_cpu))
    for simulated, plain in zip(on_device, on_cpu):  # real values, the CPU's
        torch.testing.assert_close(simulated.cpu(), plain, rtol=0, atol=0)
    assert torch.rand(2, generator=torch.Generator().manual_seed(0)).to(DEV).shape == (2,)


def test_the_simulation_counts_launches_and_host_waits(sim):
    x = torch.arange(6.0, device=DEV)
    before = sim.synchronisations
    y = (x + 1.0) * 2.0  # two launches, no wait
    assert sim.synchronisations == before and sim.ops["add"] == 1 and sim.ops["mul"] == 1
    waits = [lambda: y.sum().item(), lambda: y[y > 4.0], lambda: torch.nonzero(y),
             lambda: torch.repeat_interleave(torch.tensor([1, 2], device=DEV)),
             lambda: y.cpu()]
    for k, wait in enumerate(waits, 1):
        wait()
        assert sim.synchronisations == before + k
    torch.repeat_interleave(torch.tensor([1, 2], device=DEV), output_size=3)
    y[torch.tensor([0, 2], device=DEV)]  # integer indices: no wait
    assert sim.synchronisations == before + len(waits)


# Bodies, cameras, texture ---------------------------------------------------------------


def test_smpl_forward_backward(sim, smpl_paths):
    from kornia_tpose.body.smpl import SMPL

    body = SMPL.from_file(smpl_paths.pkl).to(DEV)  # the synthetic model's official-format file
    pose = torch.zeros(2, 24, 3, device=DEV)
    pose[:, 0, 0] = math.pi
    pose = (pose + 0.1 * torch.randn(2, 24, 3, device=DEV)).requires_grad_()
    betas = torch.randn(2, 10, device=DEV, requires_grad=True)
    out = body(pose=pose, betas=betas, transl=torch.zeros(2, 3, device=DEV))
    (out.vertices.square().sum() + out.joints.sum()).backward()
    assert _on_device(out.vertices, out.joints, pose.grad, betas.grad)
    rot = axis_angle_to_rotmat(pose.detach())
    assert _on_device(body(pose=rot, pose_type="rotmat", betas=betas.detach()[:, :4]).vertices)


def test_anny_forward_backward(sim):
    from kornia_tpose.body.anny import anny_body, find_converted

    if find_converted() is None:
        pytest.skip("no converted Anny file in the cache (kornia-tpose convert-anny)")
    body = anny_body(progress=False).to(DEV)
    pose = (0.05 * torch.randn(2, body.num_joints, 3, device=DEV)).requires_grad_()
    betas = torch.rand(2, body.num_betas, device=DEV, requires_grad=True)
    out = body(pose=pose, betas=betas)
    out.vertices.sum().backward()
    assert _on_device(out.vertices, pose.grad, betas.grad)


def test_texture_mapper_with_both_cameras(sim, smpl_paths):
    from kornia_tpose.losses import texture_consistency_loss
    from kornia_tpose.texture import TextureMapper

    body = synthetic_smpl().to(DEV)
    mapper = TextureMapper.from_obj(smpl_paths.obj, resolution=16).to(DEV)
    verts = _posed_vertices(body)
    cam = _camera(2)
    images = torch.rand(2, 3, 32, 32, device=DEV)
    mask = torch.ones(2, 1, 32, 32, device=DEV)
    maps = mapper(images, verts, cam, person_mask=mask)
    loss = texture_consistency_loss(maps.texture, maps.visibility,
                                    torch.tensor([0, 0], device=DEV))
    loss.backward()
    pinhole = cam.to_pinhole(500.0, (32, 32))  # a kornia PinholeCamera
    assert type(pinhole).__module__.startswith("kornia")
    perspective = mapper(images, verts.detach(), pinhole)
    assert _on_device(maps.texture, maps.visibility, perspective.texture, loss)
    assert _on_device(cam.project(verts), WeakPerspectiveCamera.from_pinhole(pinhole).scale)


# Losses and metrics ---------------------------------------------------------------------


def test_each_loss(sim):
    from kornia_tpose import losses as L

    b = 4
    group = torch.tensor([0, 0, 1, 1], device=DEV)
    tex = torch.rand(b, 3, 8, 8, device=DEV, requires_grad=True)
    vis = (torch.rand(b, 1, 8, 8, device=DEV) > 0.3).float()
    values = []
    for penalty in ("l1", "l2", "charbonnier"):
        values.append(L.texture_consistency_loss(tex, vis, group, penalty=penalty))
        values.append(L.texture_consistency_loss(tex, vis, group, penalty=penalty,
                                                 photometric=True))
    values.append(L.texture_consistency_loss(tex, vis, group, pairs="consecutive",
                                             reduction="none"))
    values += list(L.fit_gain_bias(tex[:2], tex[2:], vis[:2] * vis[2:]))
    betas = torch.randn(b, 10, device=DEV, requires_grad=True)
    values.append(L.shape_consistency_loss(betas, group))
    verts = torch.randn(b, 30, 3, device=DEV, requires_grad=True)
    rot = axis_angle_to_rotmat(torch.randn(b, 3, device=DEV))
    values.append(L.mesh_consistency_loss(verts, group))
    values.append(L.mesh_consistency_loss(verts, group, rotation=rot,
                                          translation=torch.randn(b, 3, device=DEV),
                                          center=True))
    cam = _camera(b)
    joints = torch.randn(b, 24, 3, device=DEV)
    kp = torch.rand(b, 24, 3, device=DEV)
    values.append(L.keypoint_loss(joints, kp[..., :2], kp[..., 2], camera=cam))
    values.append(L.keypoint_loss(joints, kp, camera=cam.to_pinhole(500.0, (32, 32))))
    scores = torch.rand(b, 24, device=DEV)
    values += [L.lsgan_generator_loss(scores), L.lsgan_discriminator_loss(scores, scores)]
    rotmats = axis_angle_to_rotmat(torch.randn(b, 24, 3, device=DEV))
    mask = torch.tensor([True, False, True, True], device=DEV)
    values.append(L.smpl_parameter_loss(rotmats, rotmats, betas, betas.detach(), mask))
    values.append(L.joints3d_loss(joints, joints, mask, torch.rand(b, 24, device=DEV)))
    values += [L.vertex_loss(verts, verts.detach(), mask), L.shape_prior_loss(betas),
               L.camera_scale_loss(torch.rand(b, device=DEV))]
    masks = torch.zeros(b, 1, 16, 16, device=DEV)
    masks[:, :, 4:12, 4:12] = 1
    values.append(L.silhouette_loss(torch.rand(b, 20, 2, device=DEV) * 2 - 1,
                                    L.SilhouetteTarget.from_masks(masks)))
    values += list(L.group_pairs(group, "consecutive")) + [L.first_in_group(group)]
    assert _on_device(*values)
    sum(v.sum() for v in values if v.is_floating_point()).backward()
    assert _on_device(tex.grad, betas.grad, verts.grad)


def test_texturepose_loss_every_term(sim):
    from kornia_tpose.losses import LossInputs, SilhouetteTarget, TexturePoseLoss

    b = 4
    names = ["texture", "shape", "mesh", "keypoints", "adversarial", "smpl", "joints3d",
             "vertices", "betas_norm", "camera_scale", "silhouette"]
    loss = TexturePoseLoss({n: 1.0 for n in names}).to(DEV)
    cam = _camera(b)
    rot = axis_angle_to_rotmat(torch.randn(b, 24, 3, device=DEV))
    masks = torch.zeros(b, 1, 16, 16, device=DEV)
    masks[:, :, 4:12, 4:12] = 1
    inputs = LossInputs(
        group=torch.tensor([0, 0, 1, 1], device=DEV),
        texture=torch.rand(b, 3, 8, 8, device=DEV), visibility=torch.ones(b, 1, 8, 8, device=DEV),
        betas=torch.randn(b, 10, device=DEV, requires_grad=True),
        mesh_vertices=torch.randn(b, 30, 3, device=DEV), joints=torch.randn(b, 24, 3, device=DEV),
        camera=cam, camera_scale=cam.scale, keypoints=torch.rand(b, 24, 2, device=DEV),
        keypoint_confidence=torch.rand(b, 24, device=DEV),
        fake_scores=torch.rand(b, 24, device=DEV), pred_rotmats=rot, gt_rotmats=rot,
        gt_betas=torch.randn(b, 10, device=DEV),
        smpl_mask=torch.ones(b, dtype=torch.bool, device=DEV),
        pred_joints3d=torch.randn(b, 24, 3, device=DEV),
        gt_joints3d=torch.randn(b, 24, 3, device=DEV),
        pred_vertices=torch.randn(b, 30, 3, device=DEV),
        gt_vertices=torch.randn(b, 30, 3, device=DEV),
        projected_vertices=torch.rand(b, 20, 2, device=DEV) * 2 - 1,
        silhouette=SilhouetteTarget.from_masks(masks),
    )
    out = loss(inputs)
    assert sorted(out.terms) == sorted(names)
    out.total.backward()
    assert _on_device(out.total, inputs.betas.grad, *out.terms.values())


def test_metrics(sim):
    from kornia_tpose.metrics import MPJPE, PAMPJPE, mpjpe, n_mpjpe, pa_mpjpe
    from kornia_tpose.metrics import segmentation as S
    from kornia_tpose.metrics.procrustes import procrustes_align, scale_align

    a, b = torch.randn(4, 14, 3, device=DEV), torch.randn(4, 14, 3, device=DEV)
    values = [mpjpe(a, b), pa_mpjpe(a, b), n_mpjpe(a, b), scale_align(a, b),
              mpjpe(a, b, root=[2, 3], joints=[0, 1, 2, 3, 5]), procrustes_align(a, b).aligned]
    for cls in (MPJPE, PAMPJPE):
        metric = cls().to(DEV)
        metric.update(a, b)
        values.append(metric.compute())
    pred = torch.randint(0, 3, (2, 8, 8), device=DEV)
    target = torch.randint(0, 3, (2, 8, 8), device=DEV)
    values += [v for v in vars(S.segmentation_scores(pred, target, 3)).values()
               if isinstance(v, torch.Tensor)]
    for cls in (S.SegmentationAccuracy, S.SegmentationF1):
        metric = cls(num_classes=3).to(DEV)
        metric.update(pred, target)
        values.append(metric.compute())
    assert _on_device(*values)


# Models, renderer -----------------------------------------------------------------------


def test_regressors_and_discriminator(sim):
    from kornia_tpose.models import PoseRegressor, PoseShapeDiscriminator, SmallConvBackbone
    from kornia_tpose.models.keypoint_regressor import KeypointRegressor

    reg = PoseRegressor(SmallConvBackbone(width=4, depth=2, feature_dim=8), hidden=16).to(DEV)
    out = reg(torch.rand(2, 3, 32, 32, device=DEV))
    kp_reg = KeypointRegressor(24, embed_dim=8, hidden=16).to(DEV)
    kp_out = kp_reg(torch.rand(2, 24, 2, device=DEV), torch.ones(2, 24, device=DEV))
    disc = PoseShapeDiscriminator(pose_hidden=8).to(DEV)
    scores = disc(axis_angle_to_rotmat(torch.randn(2, 23, 3, device=DEV)),
                  torch.randn(2, 10, device=DEV))
    (scores.sum() + out.rot6d.sum() + out.betas.sum() + out.camera.sum()
     + kp_out.rot6d.sum()).backward()
    assert _on_device(scores, out.rot6d, kp_out.rot6d,
                      *(p.grad for p in reg.parameters() if p.grad is not None))


def test_renderer(sim, smpl_paths):
    from kornia_tpose.render import MeshRenderer, rasterize_mesh
    from kornia_tpose.render.renderer import render_mesh
    from kornia_tpose.texture import load_uv_obj

    body = synthetic_smpl().to(DEV)
    verts = _posed_vertices(body).detach()
    cam = _camera(2)
    frags = rasterize_mesh(verts, body.faces, cam, (24, 24))
    colours = torch.rand(1, verts.shape[1], 3, device=DEV).expand(2, -1, -1)
    shaded = MeshRenderer((24, 24)).to(DEV)(verts, body.faces, cam, vertex_colors=colours)
    layout = load_uv_obj(smpl_paths.obj)
    textured = render_mesh(verts, body.faces, cam, (24, 24),
                           texture=torch.rand(1, 3, 8, 8, device=DEV),
                           uv=torch.from_numpy(layout.uv).float().to(DEV),
                           uv_faces=torch.from_numpy(layout.uv_faces).to(DEV))
    assert _on_device(frags.pix_to_face, shaded.image, textured.image)


# Training and fitting -------------------------------------------------------------------


def test_module_training_step_with_discriminator(sim, smpl_paths, tmp_path):
    from kornia_tpose.models import PoseRegressor, PoseShapeDiscriminator, SmallConvBackbone
    from kornia_tpose.texture import TextureMapper, load_uv_obj
    from kornia_tpose.training.data.dataset import SampleListDataset, collate_samples
    from kornia_tpose.training.lightning.module import TexturePoseConfig, TexturePoseModule
    from kornia_tpose.training.prior.adversarial import discriminator_step
    from kornia_tpose.training.synthetic.benchmark import SyntheticConfig, make_synthetic_benchmark
    from kornia_tpose.training.synthetic.motion import real_pose_pool

    body = synthetic_smpl()
    tiny = SyntheticConfig(train_subjects=1, test_subjects=0, clips_per_subject=1,
                           frames_per_clip=2, views=2, image_size=32, texture_resolution=16,
                           keypoint_noise=0.0, seed=7)
    data = make_synthetic_benchmark(tiny, body, load_uv_obj(smpl_paths.obj), cache_dir=tmp_path)
    config = TexturePoseConfig(lr=1e-3, weights=replace(TexturePoseConfig().weights,
                                                        silhouette=1.0, mesh=1.0))
    regressor = PoseRegressor(SmallConvBackbone(width=4, depth=2, feature_dim=8), hidden=16)
    real = real_pose_pool(10, 16, seed=0)
    module = TexturePoseModule(regressor, body, mapper=TextureMapper.from_obj(smpl_paths.obj, 8),
                               discriminator=PoseShapeDiscriminator(pose_hidden=8),
                               real_poses=real, config=config).to(DEV)
    train = SampleListDataset(data.samples(data.indices("train"), labels="keypoints"))
    batch = collate_samples([train[i] for i in range(len(train))]).to(DEV)
    result, _, fakes = module._losses(batch)
    result.total.backward()
    optimiser = torch.optim.Adam(module.discriminator.parameters(), 1e-3)
    discriminator_step(module.discriminator, optimiser, module.real_poses, *fakes,
                       module._generator, shape=module._real_shapes)
    assert {"texture", "adversarial", "silhouette"} <= set(result.terms)
    assert _on_device(result.total, *(p for p in module.discriminator.parameters()))


def test_fit_frames_with_depth_search(sim, smpl_paths):
    from kornia_tpose.texture import TextureMapper, load_uv_obj
    from kornia_tpose.training.fitting.fit import FitConfig, fit_frames
    from kornia_tpose.training.synthetic.motion import real_pose_pool

    body = synthetic_smpl().to(DEV)
    mapper = TextureMapper.from_obj(smpl_paths.obj, 8).to(DEV)
    real = real_pose_pool(body.num_betas, 16, seed=0)
    weights = LossWeights(keypoints=1.0, texture=1.0, shape=1.0, adversarial=1.0,
                          silhouette=1.0, betas_norm=1e-3, mesh=1.0)
    config = FitConfig(steps=2, weights=weights, discriminator_warmup=1, real_batch=4,
                       visibility_every=1, photometric=True, silhouette_points=20,
                       depth_search=True, depth_search_step=1, depth_search_rounds=1)
    b = 4
    layout = load_uv_obj(smpl_paths.obj)
    face_uv = torch.from_numpy(layout.uv).float().to(DEV)[
        torch.from_numpy(layout.uv_faces).to(DEV)]
    extrinsics = torch.eye(4, device=DEV).repeat(b, 1, 1)
    extrinsics[:, :3, :3] = axis_angle_to_rotmat(0.1 * torch.randn(b, 3, device=DEV))
    fitted = fit_frames(body, torch.rand(b, 3, 32, 32, device=DEV),
                        torch.rand(b, 14, 2, device=DEV) * 2 - 1, torch.ones(b, 14, device=DEV),
                        torch.tensor([0, 0, 1, 1], device=DEV), list(range(14)), config=config,
                        mapper=mapper, real=real, person_mask=torch.ones(b, 1, 32, 32, device=DEV),
                        target_joints=torch.randn(b, 24, 3, device=DEV), face_uv=face_uv,
                        extrinsics=extrinsics, generator=torch.Generator().manual_seed(0))
    assert _on_device(fitted.rot6d, fitted.betas, fitted.camera)


def test_demo_ablation_leaves_the_body_where_it_was(sim, tmp_path, monkeypatch):
    from kornia_tpose.training.commands import demo
    from kornia_tpose.training.fitting.fit import FitConfig
    from kornia_tpose.training.synthetic.benchmark import SyntheticConfig

    monkeypatch.setenv("KORNIA_TPOSE_CACHE", str(tmp_path))
    body, layout, _ = demo.load_body("synthetic", None, None)
    data = SyntheticConfig(train_subjects=0, test_subjects=1, clips_per_subject=1,
                           frames_per_clip=2, image_size=32, texture_resolution=16)
    fit = FitConfig(steps=2, discriminator_warmup=1, real_batch=4)
    mono = demo.DemoConfig(data=data, fit=fit, seeds=1, texture_resolution=8, real_poses=16,
                           runs=("b",))
    multi = replace(demo.multiview_config(1), data=replace(data, views=2), fit=fit,
                    texture_resolution=8, real_poses=16, runs=("b",))
    for config in (mono, multi):  # the demo runs both with the same body
        result = demo.run_ablation(body, layout, config, None, progress=False, device=DEV)
        assert math.isfinite(result["runs"]["b"]["mpjpe"][0])
        assert all(t.device.type == "cpu" and not is_simulated(t) for t in body.buffers())


def test_training_protocol_trains_on_the_device_and_leaves_the_body(sim, tmp_path,
                                                                    monkeypatch):
    from kornia_tpose.training.commands import demo
    from kornia_tpose.training.lightning import protocol
    from kornia_tpose.training.lightning.protocol import ProtocolConfig, run_protocol
    from kornia_tpose.training.synthetic.benchmark import SyntheticConfig

    def place_only(module, loader, steps, device, progress=False):
        # Lightning's Trainer knows no simulated accelerator: the module is moved, and
        # the data generation, the mapper and the evaluation run as in training
        module.to(device)
        return 0.0

    monkeypatch.setattr(protocol, "train_module", place_only)
    monkeypatch.setenv("KORNIA_TPOSE_CACHE", str(tmp_path))
    body, layout, _ = demo.load_body("synthetic", None, None)
    data = SyntheticConfig(train_subjects=1, test_subjects=1, clips_per_subject=1,
                           frames_per_clip=2, image_size=32, texture_resolution=16)
    config = ProtocolConfig(data=data, seeds=1, steps=1, groups_per_batch=1,
                            texture_resolution=8, real_poses=16, runs=("b",))
    result = run_protocol(body, layout, config, device=DEV)
    assert math.isfinite(result["runs"]["b"]["pa_mpjpe"][0])
    assert all(t.device.type == "cpu" and not is_simulated(t) for t in body.buffers())


def test_demo_on_a_data_folder_fits_on_the_device(sim, tmp_path, monkeypatch):
    from kornia_tpose.cli import build_parser
    from kornia_tpose.training.commands import demo
    from kornia_tpose.training.data.folder import write_folder

    generator = torch.Generator().manual_seed(0)
    folder = write_folder(tmp_path / "data", torch.rand(2, 3, 32, 32, generator=generator),
                          torch.rand(2, 24, 2, generator=generator) * 1.6 - 0.8,
                          torch.ones(2, 24), torch.zeros(2, dtype=torch.int64),
                          torch.arange(2))
    args = build_parser().parse_args(["demo", "--quick", "--steps", "1", "--seeds", "1",
                                      "--body", "synthetic", "--data", str(folder),
                                      "--out", str(tmp_path / "out")])
    args.device = str(DEV)  # (the parser accepts only the devices that exist here)
    placements = []

    def fit_frames(body, images, *rest, **kwargs):
        placements.append(_on_device(images, *rest[:3], *body.buffers()))
        return fit(body, images, *rest, **kwargs)

    fit = demo.fit_frames
    monkeypatch.setattr(demo, "fit_frames", fit_frames)
    assert demo.run_demo(args) == 0
    assert placements == [True, True]  # runs (a) and (b), on the device


# The slow references --------------------------------------------------------------------


def test_naive_references_on_the_device(sim):
    from kornia_tpose.losses import fit_gain_bias_naive, silhouette_loss_naive
    from kornia_tpose.metrics import procrustes_align_naive

    aligned = procrustes_align_naive(torch.randn(2, 5, 3, device=DEV),
                                     torch.randn(2, 5, 3, device=DEV))
    gain, bias = fit_gain_bias_naive(torch.rand(2, 3, 4, 4, device=DEV),
                                     torch.rand(2, 3, 4, 4, device=DEV),
                                     torch.ones(2, 1, 4, 4, device=DEV))
    masks = torch.zeros(1, 1, 4, 4, device=DEV)
    masks[..., 1:3, 1:3] = 1
    silhouette = silhouette_loss_naive(torch.rand(1, 3, 2, device=DEV) * 2 - 1, masks)
    assert _on_device(aligned.aligned, aligned.scale, aligned.rotation, aligned.translation,
                      gain, bias, silhouette)
