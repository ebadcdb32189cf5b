"""What the texture term can and cannot see in the demo's per-frame fits (issue #13's diagnostics).

On the demo's held-out clips (the **validation** data seeds, 500, 1500, 2500, ...),
this fits run (a) of :data:`~kornia_tpose.training.commands.demo.RUNS` (2D keypoints + GAN
prior) and measures, per seed:

1. **Where (a) is wrong.** Its joint error, pelvis-centred in the camera frame, split
   into the image axes ``x, y`` and the depth axis ``z`` (RMS over joints, mm, and
   the share of the squared error along ``z``).
2. **Depth blindness.** Every limb of every true pose mirrored in depth
   (:func:`~kornia_tpose.training.fitting.depth_ambiguity.flip_bone_depth`): the largest
   change of the texture maps ``A`` over all texels, and the share of texels whose
   visibility ``V`` changes. Under the weak-perspective camera a texel samples the
   image at ``s * (x, y) + t``, so ``A`` does not depend on any vertex's depth and
   the texture term's gradient has no depth component; only the non-differentiated
   ``V`` does (``tests/texture/test_depth_invariance.py`` pins it).
3. **Co-visibility.** The share of a frame's visible texels also visible in another
   frame of its group, averaged over the ordered pairs: at the true poses and at
   (a)'s fits, for the clips (monocular) and for 4 calibrated views of an instant
   (multi-view data of the same seed).
4. **The landscape from (a) to the truth.** Along the path from (a)'s fit to the
   true parameters (rotations by geodesic interpolation per joint, betas and camera
   linearly; ``alpha = 0`` is (a), ``1`` the truth): PA-MPJPE, the keypoint term, the
   paper's texture term (L1 over co-visible texels, the demo's settings) and the
   texture reprojection error
   (:func:`~kornia_tpose.training.fitting.depth_ambiguity.texture_reprojection_error`, which
   scores all person pixels).

5. **The ceiling of image-plane supervision** (``--ceiling``). Texture consistency
   supervises the fit only through where the surface projects in each image. Its
   best case is therefore an *oracle*: the true 2D projections of about 800 surface points
   (every ``N // 800``-th vertex: 807 of Anny's; the true camera), added to the keypoint term of (a)
   as extra keypoints (:class:`SurfaceMarkers`), weighing together as much as the
   body keypoints. A signal the texture term can never
   beat: it ties every frame to the truth, not just the frames to each other, on
   every point, not only the co-visible texels with colour contrast. Fitted as the
   demo fits (same initialisation, steps and generator), on the monocular clips and on
   the 4 calibrated views (there also with mesh consistency, the multi-view (b)'s
   geometry term), beside (a), the demo's (b) and (c). ``--keypoints lsp14`` gives
   every fit the 2D keypoints of the 14 joints LSP-style data annotates only
   (:data:`LSP_LIKE_JOINTS`; the paper's training sets), the errors staying over all
   24 joints.

6. **The silhouette term** (``--silhouette``): the remedy for hiding that does not
   depend on visibility (:func:`~kornia_tpose.losses.silhouette.silhouette_loss`: the
   projected vertices inside the person mask and covering it), added to (a), to
   texture (+ shape) consistency (:func:`texture_row`, the demo's (b) without it) and,
   on the views, to mesh consistency alone, at the weights of
   :data:`SILHOUETTE_WEIGHTS`; the same shared start as measurement 5. ``--keypoints``
   applies to it too. The demo's (b) is one of these rows (weight 1 on the clips, 0.1
   on the views: chosen here, on the validation seeds).

Prints the CPU and the tables; writes ``texture_signal.json`` into ``--out``.

Run: ``python -m benchmarks.texture_signal [--seeds 3] [--steps 100] [--ceiling]
[--silhouette] [--keypoints all|lsp14] [--out DIR] [--quick]`` (about 3 minutes of CPU
time per seed with the Anny body, about 2 more with ``--ceiling`` and about 10 more
with ``--silhouette``).
"""

from __future__ import annotations

import json
import math
import statistics
import time
from dataclasses import replace
from pathlib import Path

import torch
from torch import nn

from benchmarks.common import diagnostic_parser
from benchmarks.machine import cpu_name
from kornia_tpose.body.joints import SMPL_JOINT_NAMES
from kornia_tpose.geometry.camera import WeakPerspectiveCamera
from kornia_tpose.geometry.rotations import (
    axis_angle_to_rotmat,
    rot6d_to_rotmat,
    rotmat_to_axis_angle,
)
from kornia_tpose.losses.composite import LossWeights
from kornia_tpose.losses.keypoints import keypoint_loss
from kornia_tpose.losses.texture_consistency import texture_consistency_loss
from kornia_tpose.metrics.mpjpe import pa_mpjpe
from kornia_tpose.texture.blur import blur_images
from kornia_tpose.texture.mapper import TextureMapper
from kornia_tpose.training.bodies import load_body
from kornia_tpose.training.commands.demo import (
    MULTIVIEW_RUNS,
    RUNS,
    DemoConfig,
    multiview_config,
)
from kornia_tpose.training.fitting.depth_ambiguity import (
    LIMB_BONES,
    consensus_of_others,
    flip_bone_depth,
    texture_reprojection_error,
)
from kornia_tpose.training.fitting.fit import fit_frames, initial_parameters, mean_real_pose
from kornia_tpose.training.synthetic.benchmark import SyntheticConfig, make_synthetic_benchmark
from kornia_tpose.training.synthetic.motion import real_pose_pool

#: The validation data seeds of the demo (``docs/demo.rst``): nothing is chosen here
#: from the evaluation seeds 0, 1000, 2000.
VALIDATION_SEED = 500
ALPHAS = (0.0, 0.25, 0.5, 0.75, 1.0)
#: Surface points of the image-plane oracle (measurement 5).
ORACLE_POINTS = 800
#: The silhouette weights of measurement 6.
SILHOUETTE_WEIGHTS = (0.03, 0.1, 1.0)


def error_components(pred: torch.Tensor, target: torch.Tensor) -> dict[str, float]:
    """RMS joint error along the camera axes (mm), pelvis-centred; share of it in depth."""
    diff = (pred - pred[:, :1]) - (target - target[:, :1])
    squared = diff.square().mean((0, 1))
    return {"x_mm": 1000 * float(squared[0].sqrt()), "y_mm": 1000 * float(squared[1].sqrt()),
            "z_mm": 1000 * float(squared[2].sqrt()),
            "depth_share": float(squared[2] / squared.sum().clamp_min(1e-12))}


def covisible_share(visibility: torch.Tensor, group: torch.Tensor) -> float:
    """Mean over ordered pairs ``(i, j)`` of a group of ``|V_i & V_j| / |V_i|``."""
    seen = visibility.flatten(1) > 0.5
    shares = []
    for g in torch.unique(group).tolist():
        members = torch.nonzero(group == g).flatten().tolist()
        for i in members:
            for j in members:
                if i != j and bool(seen[i].any()):
                    shares.append(float((seen[i] & seen[j]).sum() / seen[i].sum()))
    return statistics.fmean(shares) if shares else float("nan")


def interpolate_rotations(start: torch.Tensor, end: torch.Tensor, alpha: float) -> torch.Tensor:
    """Geodesic interpolation ``R_0 exp(alpha log(R_0^T R_1))`` of ``(..., 3, 3)`` rotations."""
    step = rotmat_to_axis_angle(start.transpose(-1, -2) @ end)
    return start @ axis_angle_to_rotmat(alpha * step)


def flip_all_limbs(body, rotmats: torch.Tensor, betas: torch.Tensor) -> torch.Tensor:
    """Every limb bone of :data:`LIMB_BONES` mirrored in depth, one after the other."""
    parents = [int(p) for p in body.parents.tolist()]
    for bone in LIMB_BONES:
        joints = body(pose=rotmats, betas=betas, pose_type="rotmat").joints
        rotmats = flip_bone_depth(rotmats, joints, parents, bone)
    return rotmats


class Scene:
    """One seed's held-out frames with what the measurements need."""

    def __init__(self, body, layout, data_config: SyntheticConfig, grouping: str,
                 resolution: int, blur: float):
        data = make_synthetic_benchmark(data_config, body, layout)
        test = data.indices("test")
        self.images, self.joints = data.images[test], data.joints3d[test]
        self.keypoints, self.confidence = data.keypoints[test], data.confidence[test]
        self.group = data.groups(grouping)[test]
        self.masks = data.masks[test][:, None]
        self.rotmats = axis_angle_to_rotmat(data.pose[test])
        self.betas = data.betas[test].to(self.images.dtype)
        self.camera = data.camera[test].to(self.images.dtype)
        self.extrinsics = data.extrinsics[test][:, :3, :3] if grouping == "instant" else None
        self.mapper = TextureMapper.from_layout(layout, resolution, faces=body.faces)
        self.face_uv = torch.from_numpy(layout.uv[layout.uv_faces]).to(self.images.dtype)
        self.blurred = blur_images(self.images, blur)
        self.body = body

    def maps(self, rotmats: torch.Tensor, betas: torch.Tensor, camera: torch.Tensor):
        with torch.no_grad():
            out = self.body(pose=rotmats, betas=betas, pose_type="rotmat")
            cam = WeakPerspectiveCamera.from_vector(camera)
            return out, cam, self.mapper(self.blurred, out.vertices, cam,
                                         person_mask=self.masks)

    def terms(self, rotmats: torch.Tensor, betas: torch.Tensor,
              camera: torch.Tensor) -> dict[str, float]:
        """PA-MPJPE and the loss terms at the given parameters."""
        out, cam, maps = self.maps(rotmats, betas, camera)
        with torch.no_grad():
            total, weight = consensus_of_others(maps.texture, maps.visibility, self.group)
            reprojection = texture_reprojection_error(
                self.blurred, self.masks, out.vertices, cam, self.mapper.faces, self.face_uv,
                total, weight)
            return {
                "pa_mpjpe": float(pa_mpjpe(out.joints, self.joints)),
                "keypoints": float(keypoint_loss(cam.project(out.joints), self.keypoints,
                                                 self.confidence)),
                "texture": float(texture_consistency_loss(maps.texture, maps.visibility,
                                                          self.group)),
                "reprojection": float(reprojection.mean()),
                "covisible": covisible_share(maps.visibility, self.group),
            }


def depth_share_of_gradient(scene: Scene, rotmats, betas, camera, visibility) -> float:
    """``|dL/dz| / |dL/dvertices|`` of the paper's texture term (visibility held)."""
    with torch.no_grad():
        vertices = scene.body(pose=rotmats, betas=betas, pose_type="rotmat").vertices
    vertices = vertices.clone().requires_grad_(True)
    texture = scene.mapper.sample(scene.blurred, vertices,
                                  WeakPerspectiveCamera.from_vector(camera))
    texture_consistency_loss(texture, visibility, scene.group).backward()
    grad = vertices.grad
    return float(grad[..., 2].norm() / grad.norm().clamp_min(1e-30))


def fit_a(scene: Scene, config: DemoConfig, seed: int, steps: int):
    real = real_pose_pool(scene.body.num_betas, config.real_poses, seed, config.data.beta_std)
    fit = replace(config.fit, steps=steps, weights=RUNS["a"][1])
    result = fit_frames(scene.body, scene.images, scene.keypoints, scene.confidence,
                        scene.group, list(range(scene.body.num_joints)), config=fit,
                        mapper=scene.mapper, real=real, person_mask=scene.masks,
                        generator=torch.Generator().manual_seed(seed))
    return rot6d_to_rotmat(result.rot6d), result.betas, result.camera


def measure_seed(body, layout, config: DemoConfig, seed: int, steps: int) -> dict:
    data_config = replace(config.data, seed=config.data.seed + 1000 * seed)
    clips = Scene(body, layout, data_config, "clip", config.texture_resolution,
                  config.fit.texture_blur)
    truth = (clips.rotmats, clips.betas, clips.camera)
    rotmats, betas, camera = fit_a(clips, config, seed, steps)
    with torch.no_grad():
        fitted_joints = body(pose=rotmats, betas=betas, pose_type="rotmat").joints
    report = {"errors_of_a": error_components(fitted_joints, clips.joints)}

    _, _, true_maps = clips.maps(*truth)
    flipped = flip_all_limbs(body, clips.rotmats, clips.betas)
    _, _, flip_maps = clips.maps(flipped, clips.betas, clips.camera)
    seen = true_maps.visibility > 0.5
    report["depth_flip_of_every_limb"] = {
        "mean_texture_change": float(
            (true_maps.texture - flip_maps.texture).abs().mean(1, keepdim=True)[seen].mean()),
        "visibility_changed_share": float(
            (seen != (flip_maps.visibility > 0.5)).sum() / seen.sum()),
        "depth_share_of_gradient": depth_share_of_gradient(clips, *truth, true_maps.visibility),
    }

    views = replace(multiview_config().data, seed=data_config.seed)
    multi = Scene(body, layout, views, "instant", config.texture_resolution,
                  config.fit.texture_blur)
    report["covisible"] = {
        "clips_truth": covisible_share(true_maps.visibility, clips.group),
        "clips_fit_a": clips.terms(rotmats, betas, camera)["covisible"],
        "multiview_truth": covisible_share(
            multi.maps(multi.rotmats, multi.betas, multi.camera)[2].visibility, multi.group),
    }
    path = []
    for alpha in ALPHAS:
        point = (interpolate_rotations(rotmats, clips.rotmats, alpha),
                 betas + alpha * (clips.betas - betas), camera + alpha * (clips.camera - camera))
        path.append({"alpha": alpha, **clips.terms(*point)})
    report["path_a_to_truth"] = path
    return report


class SurfaceMarkers(nn.Module):
    """A body whose joints are followed by some of its vertices, as extra "joints".

    Given to :func:`~kornia_tpose.training.fitting.fit.fit_frames` (or to
    :class:`~kornia_tpose.training.lightning.module.TexturePoseModule`) with the
    vertices' true 2D projections appended to the keypoints, the keypoint term becomes
    the oracle of measurement 5: dense image-plane supervision of the surface. The
    other members of the :class:`~kornia_tpose.body.protocol.BodyModel` protocol are
    the wrapped body's.
    """

    def __init__(self, body: nn.Module, vertex_ids: torch.Tensor):
        super().__init__()
        self.body = body
        self.register_buffer("vertex_ids", vertex_ids.long(), persistent=False)
        self.num_joints, self.num_betas = body.num_joints, body.num_betas

    @property
    def faces(self) -> torch.Tensor:
        return self.body.faces

    @property
    def parents(self) -> torch.Tensor:
        return self.body.parents

    @property
    def joint_regressor_names(self) -> list[str]:
        return self.body.joint_regressor_names

    def regress_joints(self, vertices: torch.Tensor, regressor_name: str) -> torch.Tensor:
        return self.body.regress_joints(vertices, regressor_name)

    def forward(self, **kwargs):
        out = self.body(**kwargs)
        return replace(out, joints=torch.cat([out.joints, out.vertices[:, self.vertex_ids]], 1))


def oracle_vertex_ids(num_vertices: int, count: int = ORACLE_POINTS) -> torch.Tensor:
    """Every ``num_vertices // count``-th vertex (at least every vertex when fewer)."""
    return torch.arange(0, num_vertices, max(num_vertices // count, 1))


def oracle_targets(body, vertex_ids: torch.Tensor, rotmats: torch.Tensor, betas: torch.Tensor,
                   camera: torch.Tensor) -> torch.Tensor:
    """``(B, M, 2)`` the true normalised image positions of the oracle's vertices."""
    with torch.no_grad():
        truth = body(pose=rotmats, betas=betas, pose_type="rotmat")
        return WeakPerspectiveCamera.from_vector(camera).project(truth.vertices[:, vertex_ids])


def oracle_confidence(confidence: torch.Tensor, count: int) -> torch.Tensor:
    """``(..., count)`` confidences of the oracle's points: together as much as the keypoints'.

    The keypoint term is a confidence-weighted mean, so the points neither drown the
    body keypoints (800 points at confidence 1 would leave them 3% of the term) nor
    change the term's scale against the other terms.
    """
    total = confidence.sum(-1, keepdim=True)
    return (total / count).expand(*confidence.shape[:-1], count)


#: The body joints annotated in LSP-style data (``--keypoints lsp14``): the 14 of
#: :data:`~kornia_tpose.body.joints.LSP14_JOINT_NAMES`, with SMPL's head joint for the
#: head top. The pelvis, spine, collars, feet and hands are then not observed in 2D.
LSP_LIKE_JOINTS = tuple(SMPL_JOINT_NAMES.index(name) for name in (
    "right_ankle", "right_knee", "right_hip", "left_hip", "left_knee", "left_ankle",
    "right_wrist", "right_elbow", "right_shoulder", "left_shoulder", "left_elbow",
    "left_wrist", "neck", "head"))


def observed_confidence(confidence: torch.Tensor,
                        observed: tuple[int, ...] | None) -> torch.Tensor:
    """``confidence (B, J)`` with every joint outside ``observed`` at 0 (``None``: as is)."""
    if observed is None:
        return confidence
    keep = torch.zeros(confidence.shape[-1], dtype=confidence.dtype)
    keep[list(observed)] = 1.0
    return confidence * keep


def fit_rows(body, layout, config: DemoConfig, grouping: str, seed: int, steps: int,
             rows: dict[str, LossWeights], observed: tuple[int, ...] | None = None,
             oracle_rows: tuple[str, ...] = ()) -> dict[str, float]:
    """PA-MPJPE (mm) of one seed's fits, one per row of ``rows`` (name -> weights).

    Every row starts where (a) does (the initialisation sees the keypoints only, and
    each row's generator goes on from the draws ``fit_frames`` would have taken for
    it); the rows named in ``oracle_rows`` also get the image-plane oracle's points
    (measurement 5). ``observed``: the joints whose 2D keypoints the fits get (all
    when ``None``); the others get confidence 0 in every run (the errors are still
    over all joints).
    """
    data_config = replace(config.data, seed=config.data.seed + 1000 * seed)
    scene = Scene(body, layout, data_config, grouping, config.texture_resolution,
                  config.fit.texture_blur)
    scene.confidence = observed_confidence(scene.confidence, observed)
    joints = list(range(body.num_joints))
    real = real_pose_pool(body.num_betas, config.real_poses, seed, data_config.beta_std)
    if oracle_rows:
        ids = oracle_vertex_ids(int(body.faces.max()) + 1)
        dense = oracle_targets(body, ids, scene.rotmats, scene.betas, scene.camera)
        markers = torch.cat([scene.keypoints, dense], 1)
        marker_weight = torch.cat([scene.confidence,
                                   oracle_confidence(scene.confidence, len(ids))], 1)
        marker_joints = list(range(len(joints) + len(ids)))
    generator = torch.Generator().manual_seed(seed)
    init = initial_parameters(body, scene.keypoints, scene.confidence, joints,
                              mean_real_pose(real, generator, scene.images.dtype))
    after_init = generator.get_state()
    errors = {}
    for name, weights in rows.items():
        generator = torch.Generator()
        generator.set_state(after_init)
        kwargs = dict(config=replace(config.fit, steps=steps, weights=weights),
                      mapper=scene.mapper, real=real, person_mask=scene.masks,
                      face_uv=scene.face_uv, extrinsics=scene.extrinsics, init=init,
                      generator=generator)
        if name in oracle_rows:
            result = fit_frames(SurfaceMarkers(body, ids), scene.images, markers,
                                marker_weight, scene.group, marker_joints, **kwargs)
        else:
            result = fit_frames(body, scene.images, scene.keypoints, scene.confidence,
                                scene.group, joints, target_joints=scene.joints, **kwargs)
        with torch.no_grad():
            fitted = body(pose=result.rot6d, betas=result.betas, pose_type="rot6d").joints
        errors[name] = float(pa_mpjpe(fitted, scene.joints))
    return errors


def texture_row(grouping: str) -> LossWeights:
    """The demo's (b) without its silhouette term: texture and shape (and, for the views,
    mesh) consistency, the (b) that measurements 5 and 6 compare with."""
    table = RUNS if grouping == "clip" else MULTIVIEW_RUNS
    return replace(table["b"][1], silhouette=0.0)


def image_plane_ceiling(body, layout, config: DemoConfig, grouping: str, seed: int,
                        steps: int, observed: tuple[int, ...] | None = None
                        ) -> dict[str, float]:
    """PA-MPJPE (mm) of the fits of measurement 5 on one seed; one entry per row.

    Row ``"b"`` is :func:`texture_row` (the demo's (b) without its silhouette term).
    """
    table = RUNS if grouping == "clip" else MULTIVIEW_RUNS
    rows = {"a": table["a"][1], "a + oracle": table["a"][1], "b": texture_row(grouping),
            "c": table["c"][1]}
    if grouping == "instant":
        mesh_weights = replace(texture_row(grouping), texture=0.0)
        rows |= {"mesh": mesh_weights, "mesh + oracle": mesh_weights}
    return fit_rows(body, layout, config, grouping, seed, steps, rows, observed,
                    oracle_rows=("a + oracle", "mesh + oracle"))


def silhouette_rows(grouping: str) -> dict[str, LossWeights]:
    """Measurement 6's rows: (a), ``"texture"`` (:func:`texture_row`) and (c), and the
    silhouette term added to (a) and to ``"texture"`` (and, for the views, to mesh
    consistency alone, ``"mesh"``) at each of :data:`SILHOUETTE_WEIGHTS`."""
    table = RUNS if grouping == "clip" else MULTIVIEW_RUNS
    bases = {"a": table["a"][1], "texture": texture_row(grouping)}
    if grouping == "instant":
        bases["mesh"] = replace(texture_row(grouping), texture=0.0)
    rows = {"a": bases["a"], "texture": bases["texture"], "c": table["c"][1]}
    rows |= {name: weights for name, weights in bases.items() if name == "mesh"}
    for base, weights in bases.items():
        for weight in SILHOUETTE_WEIGHTS:
            rows[f"{base} + silhouette {weight:g}"] = replace(weights, silhouette=weight)
    return rows


def format_report(reports: list[dict]) -> str:
    lines = ["1. joint errors of (a), camera frame, pelvis-centred (RMS, mm)",
             "seed  x      y      z      share of squared error in depth"]
    for seed, r in enumerate(reports):
        e = r["errors_of_a"]
        lines.append(f"{seed:<5} {e['x_mm']:<6.1f} {e['y_mm']:<6.1f} {e['z_mm']:<6.1f} "
                     f"{100 * e['depth_share']:.0f}%")
    lines += ["", "2. every limb mirrored in depth at the true poses",
              "seed  mean |change of A| (visible texels)  V changed (share of visible)  "
              "depth share of the texture gradient"]
    for seed, r in enumerate(reports):
        d = r["depth_flip_of_every_limb"]
        lines.append(f"{seed:<5} {d['mean_texture_change']:<37.4f} "
                     f"{100 * d['visibility_changed_share']:<28.0f}% "
                     f"{d['depth_share_of_gradient']:.1e}")
    lines += ["", "3. co-visible share of a frame's visible texels, mean over pairs",
              "seed  clips, truth  clips, fits of (a)  4 views, truth"]
    for seed, r in enumerate(reports):
        c = r["covisible"]
        lines.append(f"{seed:<5} {100 * c['clips_truth']:<12.0f}% "
                     f"{100 * c['clips_fit_a']:<17.0f}% {100 * c['multiview_truth']:.0f}%")
    lines += ["", "4. from the fits of (a) (alpha 0) to the truth (alpha 1)",
              "seed  alpha  PA-MPJPE  keypoints  texture (paper)  reprojection  co-visible"]
    for seed, r in enumerate(reports):
        for p in r["path_a_to_truth"]:
            lines.append(f"{seed:<5} {p['alpha']:<6.2f} {p['pa_mpjpe']:<9.1f} "
                         f"{p['keypoints']:<10.5f} {p['texture']:<16.4f} "
                         f"{p['reprojection']:<13.4f} {100 * p['covisible']:.0f}%")
    return "\n".join(lines)


def format_ceiling(ceiling: dict[str, list[dict[str, float]]],
                   title: str = "5. the ceiling of image-plane supervision") -> str:
    """Measurement 5's (or 6's) tables: PA-MPJPE per seed and the share of (a)-(c) closed."""
    lines = [f"{title}: PA-MPJPE (mm) per seed; in brackets the share of the (a)-(c) gap "
             "closed"]
    for grouping, seeds in ceiling.items():
        lines.append(f"{'monocular clips' if grouping == 'clip' else '4 calibrated views'}:")
        for name in seeds[0]:
            cells = []
            for errors in seeds:
                gap = errors["a"] - errors["c"]
                share = (errors["a"] - errors[name]) / gap if gap > 0 else math.nan
                cells.append(f"{errors[name]:6.1f} ({100 * share:4.0f}%)")
            lines.append(f"  {name:<24} " + "  ".join(cells))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = diagnostic_parser(__doc__, seeds=3, steps=100, steps_help="fitting steps of (a)",
                               out="benchmarks/results/texture_signal")
    parser.add_argument("--ceiling", action="store_true",
                        help="also measurement 5, the image-plane oracle's fits")
    parser.add_argument("--silhouette", action="store_true",
                        help="also measurement 6, the silhouette term's fits")
    parser.add_argument("--keypoints", choices=("all", "lsp14"), default="all",
                        help="measurement 5: the 2D keypoints the fits get (lsp14: the 14 "
                        "joints LSP-style data annotates)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    body, layout, name = load_body(args.body)
    config = DemoConfig()
    config.data = replace(config.data, seed=VALIDATION_SEED)
    if args.quick:
        config.data = replace(config.data, test_subjects=1, clips_per_subject=1,
                              frames_per_clip=3, image_size=32, texture_resolution=32)
        config.texture_resolution, config.real_poses = 16, 64
        config.fit = replace(config.fit, discriminator_warmup=2, real_batch=16)
    print(f"cpu: {cpu_name()}; body: {name}; validation seeds "
          f"{[VALIDATION_SEED + 1000 * s for s in range(args.seeds)]}; (a) fitted "
          f"{args.steps} steps")
    start = time.process_time()
    reports = [measure_seed(body, layout, config, seed, args.steps)
               for seed in range(args.seeds)]
    print(format_report(reports))
    views = replace(config, data=replace(multiview_config().data, seed=config.data.seed),
                    fit=replace(config.fit, texture_start=multiview_config().fit.texture_start),
                    grouping="instant")
    if args.quick:
        views.data = replace(views.data, test_subjects=1, clips_per_subject=1,
                             frames_per_clip=2, image_size=32, texture_resolution=32)
    observed = LSP_LIKE_JOINTS if args.keypoints == "lsp14" else None
    ceiling, silhouette = {}, {}
    if args.ceiling:
        ceiling = {grouping: [image_plane_ceiling(body, layout, cfg, grouping, seed,
                                                  args.steps, observed)
                              for seed in range(args.seeds)]
                   for grouping, cfg in (("clip", config), ("instant", views))}
        print(format_ceiling(ceiling))
    if args.silhouette:
        silhouette = {grouping: [fit_rows(body, layout, cfg, grouping, seed, args.steps,
                                          silhouette_rows(grouping), observed)
                                 for seed in range(args.seeds)]
                      for grouping, cfg in (("clip", config), ("instant", views))}
        print(format_ceiling(silhouette, "6. the silhouette term"))
    print(f"CPU time {time.process_time() - start:.0f} s")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "texture_signal.json").write_text(json.dumps(
        {"body": name, "cpu": cpu_name(), "steps": args.steps, "seeds": reports,
         "ceiling": ceiling, "silhouette": silhouette, "ceiling_keypoints": args.keypoints},
        indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
