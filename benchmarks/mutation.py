"""Mutation check: plant realistic bugs one at a time and see whether the tests notice.

Each entry of :data:`MUTANTS` names one file of the package, an exact snippet of its
source (``old``, which must occur exactly once: the list fails loudly when the code
changes under it), the snippet that replaces it (``new``), the test paths that should
catch it and a one-line description. The script copies the working tree to a
temporary directory (``.git``, virtual environments, build outputs and caches left
out), checks that pytest run there imports the copy's ``kornia_tpose`` (not the
editable install of the repository), runs the baseline tests once (refusing to go
on if they fail), then for each mutant writes the change into the copy, runs
``pytest -x -q -p no:cacheprovider`` on each of its test paths in turn (up to the
first failure) with a timeout and restores the file. A mutant is **killed** when a
test fails (or errors), **survived** when the tests pass, **timeout** when they run
past the limit (counted as detected).

Mutants marked ``equivalent=True`` change no behaviour a test could observe (the
reason says why); they still run but are reported apart and not counted. The
survival rate is ``survived / (mutants - equivalent)``; the team's bar is 5%.

The figure is for the docs' testing page (``docs/testing.rst``); the check is too slow
for CI (minutes).

Run::

    python -m benchmarks.mutation                  # every mutant
    python -m benchmarks.mutation --list           # the list, checked against the code
    python -m benchmarks.mutation --only NAME ...  # a few
    python -m benchmarks.mutation --json out.json  # also write the results

Exit status: 0 when the survival rate is at most ``--max-rate`` (0.05), 1 above it,
2 when the list does not match the code or the baseline tests fail.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import queue
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

from benchmarks.machine import cpu_name

ROOT = Path(__file__).resolve().parents[1]

# Test paths by the part of the package a mutant lives in, run one after the other
# (one pytest run each) up to the first failure: the most specific first.
LOSSES = ("tests/losses", "tests/training")
TEXTURE = ("tests/texture", "tests/reference/test_texture.py", "tests/losses", "tests/training")
TRAINING = ("tests/training",)
SAMPLER = ("tests/training/test_sampler.py", "tests/training")
MODULE = ("tests/training/test_wiring_module.py", "tests/training/test_module.py",
          "tests/training")
FIT = ("tests/training/test_wiring_fit.py", "tests/training/test_fit.py", "tests/training")
METRICS = ("tests/metrics", "tests/reference/test_metrics.py", "tests/losses", "tests/training")
CAMERA = ("tests/geometry", "tests/reference/test_geometry.py", "tests/texture", "tests/losses")

# What the copy of the working tree leaves out (names, at any depth).
IGNORED = (".git", ".ci-venv", ".venv", "venv", "build", "dist", "*.egg-info", "__pycache__",
           ".pytest_cache", ".ruff_cache", "_build", "results", "outputs", ".mypy_cache")


@dataclass(frozen=True)
class Mutant:
    """One planted change.

    Attributes:
        name: a short unique id (``--only`` takes it).
        file: the file it changes, relative to the repository root.
        old: the exact source snippet it replaces (must occur once in ``file``).
        new: the replacement.
        tests: the test paths to run, relative to the repository root.
        description: what the bug does, one line.
        equivalent: the change cannot be observed (reported apart, not counted).
        reason: why it is equivalent.
    """

    name: str
    file: str
    old: str
    new: str
    tests: tuple[str, ...]
    description: str
    equivalent: bool = False
    reason: str = ""


_L = "kornia_tpose/losses/"
_T = "kornia_tpose/texture/"
_R = "kornia_tpose/training/"
_M = "kornia_tpose/metrics/"

MUTANTS: tuple[Mutant, ...] = (
    # ---- losses/texture_consistency.py ------------------------------------------------
    Mutant(
        "tc_ignores_texel_weight", _L + "texture_consistency.py",
        "        weight = weight * texel_weight.detach().to(texture.dtype)\n",
        "        weight = weight\n",
        LOSSES, "texture_consistency_loss ignores texel_weight (issue #17 bug 1)",
    ),
    Mutant(
        "tc_mean_of_pair_means", _L + "texture_consistency.py",
        "    total = denominator.sum()\n"
        "    return numerator.sum() / torch.where(total > 0, total, torch.ones_like(total))\n",
        "    return (numerator / denominator.clamp_min(1e-12)).mean()\n",
        LOSSES, "texture loss: mean of per-pair means instead of pooling the co-visible texels",
    ),
    Mutant(
        "tc_no_channel_normalisation", _L + "texture_consistency.py",
        "    denominator = denominator * texture.shape[1]\n",
        "    denominator = denominator\n",
        LOSSES, "texture loss normalised by the texels only, not texels x channels",
    ),
    Mutant(
        "tc_source_visibility_only", _L + "texture_consistency.py",
        "    mask = weight.index_select(0, i) * weight.index_select(0, j)\n",
        "    mask = weight.index_select(0, i)\n",
        LOSSES, "texture loss masks with the first frame's visibility, not the co-visibility",
    ),
    Mutant(
        "tc_visibility_not_detached", _L + "texture_consistency.py",
        "    weight = visibility.detach().to(texture.dtype)\n",
        "    weight = visibility.to(texture.dtype)\n",
        LOSSES, "texture loss differentiates through the visibility",
    ),
    Mutant(
        "tc_photometric_differentiated", _L + "texture_consistency.py",
        "        with torch.no_grad():\n"
        "            # index_select: its backward",
        "        if True:\n"
        "            # index_select: its backward",
        LOSSES, "the photometric gain/bias fit is differentiated (the net can degrade it)",
    ),
    Mutant(
        "tc_photometric_on_target", "kornia_tpose/kernels/pairs.py",
        "        source = gain[..., None, None] * source + bias[..., None, None]\n",
        "        target = gain[..., None, None] * target + bias[..., None, None]\n",
        LOSSES, "the photometric gain/bias is applied to the second frame instead of the first",
    ),
    Mutant(
        "tc_module_drops_texel_weight", _L + "texture_consistency.py",
        "            texel_weight=texel_weight,\n",
        "            texel_weight=None,\n",
        LOSSES, "TextureConsistencyLoss.forward does not pass texel_weight on",
    ),
    Mutant(
        "tc_module_drops_penalty", _L + "texture_consistency.py",
        "            penalty=self.penalty,\n",
        '            penalty="l1",\n',
        LOSSES, "TextureConsistencyLoss ignores its penalty option",
    ),
    # ---- losses/pairs.py --------------------------------------------------------------
    Mutant(
        "pairs_include_self", _L + "pairs.py",
        "torch.triu(same, diagonal=1)",
        "torch.triu(same, diagonal=0)",
        LOSSES, "group_pairs pairs every frame with itself too (zero residuals dilute losses)",
    ),
    Mutant(
        "pairs_consecutive_sorted_positions", _L + "pairs.py",
        "    return order[link], order[link + 1]\n",
        "    return link, link + 1\n",
        LOSSES, "consecutive pairs returned as positions in the sorted order, not batch indices",
    ),
    Mutant(
        "first_in_group_self", _L + "pairs.py",
        "    return same.to(torch.uint8).argmax(dim=1)\n",
        "    return torch.arange(group.shape[0], device=group.device)\n",
        LOSSES, "first_in_group returns each frame itself (meshes stay in their own view)",
    ),
    Mutant(
        "pairwise_penalty_per_pair_sum", _L + "pairs.py",
        "    return residual.sum() / max(residual.numel(), 1)\n",
        "    return residual.sum() / max(residual.shape[0], 1)\n",
        LOSSES, "pairwise_penalty sums over the elements (mean over pairs only)",
    ),
    # ---- losses/penalties.py, photometric.py ------------------------------------------
    Mutant(
        "charbonnier_no_offset", _L + "penalties.py",
        "    return torch.sqrt(x * x + eps * eps) - eps\n",
        "    return torch.sqrt(x * x + eps * eps)\n",
        LOSSES, "Charbonnier penalty without the -eps (not zero at zero)",
    ),
    Mutant(
        "l2_half", _L + "penalties.py",
        "        return x * x\n",
        "        return 0.5 * x * x\n",
        LOSSES, "the l2 penalty is x^2 / 2",
    ),
    Mutant(
        "photometric_bias_without_gain", _L + "photometric.py",
        "    bias = mean_t - gain * mean_s\n",
        "    bias = mean_t - mean_s\n",
        LOSSES, "photometric bias ignores the gain (b = mean_t - mean_s)",
    ),
    Mutant(
        "photometric_unnormalised_variance", _L + "photometric.py",
        "    var = (w * ds * ds).sum(-1) / safe_n\n",
        "    var = (w * ds * ds).sum(-1)\n",
        LOSSES, "photometric fit: the variance is not divided by the weight sum",
    ),
    # ---- losses/shape_consistency.py, mesh_consistency.py -----------------------------
    Mutant(
        "shape_ignores_pairs", _L + "shape_consistency.py",
        "    return pairwise_penalty(betas, group, pairs=pairs, penalty=penalty, eps=eps)\n",
        '    return pairwise_penalty(betas, group, pairs="all", penalty=penalty, eps=eps)\n',
        LOSSES, "shape_consistency_loss ignores pairs='consecutive'",
    ),
    Mutant(
        "mesh_center_over_batch", _L + "mesh_consistency.py",
        "        vertices = vertices - vertices.mean(dim=1, keepdim=True)\n",
        "        vertices = vertices - vertices.mean(dim=0, keepdim=True)\n",
        LOSSES, "mesh consistency centre=True subtracts the batch mean, not each mesh's centroid",
    ),
    Mutant(
        "mesh_view_change_reversed", _L + "mesh_consistency.py",
        "    return to_view(vertices, rotation, translation, "
        "rotation[first], translation[first])\n",
        "    return to_view(vertices, rotation[first], translation[first], "
        "rotation, translation)\n",
        LOSSES, "meshes_in_first_view changes frames the wrong way round",
    ),
    Mutant(
        "mesh_module_drops_translation", _L + "mesh_consistency.py",
        "            translation=translation,\n",
        "            translation=None,\n",
        LOSSES, "MeshConsistencyLoss.forward drops the extrinsic translation",
    ),
    # ---- losses/keypoints.py ----------------------------------------------------------
    Mutant(
        "keypoints_normalised_by_count", _L + "keypoints.py",
        "    total = conf.sum()\n",
        "    total = conf.new_tensor(float(conf.numel()))\n",
        LOSSES, "keypoint loss divided by all keypoints, not the confidence sum",
    ),
    Mutant(
        "keypoints_mean_over_xy", _L + "keypoints.py",
        "    per_keypoint = apply_penalty(residual, penalty, eps).sum(-1)\n",
        "    per_keypoint = apply_penalty(residual, penalty, eps).mean(-1)\n",
        LOSSES, "keypoint penalty averaged over x, y instead of summed",
    ),
    Mutant(
        "keypoints_missing_not_selected", _L + "keypoints.py",
        "    residual = torch.where(seen[..., None], projected - xy, 0.0)\n",
        "    residual = projected - xy\n",
        LOSSES, "a missing keypoint's coordinates (NaN, anything) reach the keypoint loss",
    ),
    Mutant(
        "keypoints_spin_confidence_ignored", _L + "keypoints.py",
        "        return keypoints[..., :2], keypoints[..., 2]\n",
        "        return keypoints[..., :2], keypoints.new_ones(keypoints.shape[:2])\n",
        LOSSES, "SPIN-style (B, K, 3) keypoints: the confidence column is ignored",
    ),
    # ---- losses/supervised.py ---------------------------------------------------------
    Mutant(
        "joints3d_gt_not_centred", _L + "supervised.py",
        "    gt = center_on_root(gt_joints, root)\n",
        "    gt = gt_joints\n",
        LOSSES, "joints3d_loss centres the prediction but not the ground truth",
    ),
    Mutant(
        "supervised_unlabelled_in_denominator", _L + "supervised.py",
        "    weights = keep.to(pred.dtype).expand_as(residual)\n",
        "    weights = torch.ones_like(residual)\n",
        LOSSES, "supervised means count the unlabelled samples in the denominator",
    ),
    Mutant(
        "smpl_betas_weight_ignored", _L + "supervised.py",
        "    return pose + betas_weight * betas\n",
        "    return pose + betas\n",
        LOSSES, "smpl_parameter_loss ignores betas_weight",
    ),
    Mutant(
        "joints3d_module_default_root", _L + "supervised.py",
        "            root=self.root,\n",
        "            root=(2, 3),\n",
        LOSSES, "Joints3dLoss ignores its root option (always SPIN's mid-hip)",
    ),
    # ---- losses/adversarial.py --------------------------------------------------------
    Mutant(
        "lsgan_discriminator_targets_swapped", _L + "adversarial.py",
        "    real = _mean_over_batch((real_scores - 1.0) ** 2)\n"
        "    fake = _mean_over_batch(fake_scores**2)\n",
        "    real = _mean_over_batch(real_scores**2)\n"
        "    fake = _mean_over_batch((fake_scores - 1.0) ** 2)\n",
        LOSSES, "LSGAN discriminator loss: real pushed to 0 and fake to 1",
    ),
    Mutant(
        "lsgan_generator_target_zero", _L + "adversarial.py",
        "    return _mean_over_batch((fake_scores - 1.0) ** 2).sum()\n",
        "    return _mean_over_batch(fake_scores**2).sum()\n",
        LOSSES, "LSGAN generator loss pushes the fakes' scores to 0 (the fake target)",
    ),
    Mutant(
        "lsgan_mean_over_discriminators", _L + "adversarial.py",
        "    return (real + fake).sum()\n",
        "    return (real + fake).mean()\n",
        LOSSES, "LSGAN discriminator loss averaged over the D columns instead of summed",
    ),
    Mutant(
        "real_sampler_drops_last_joint", _R + "prior/real_poses.py",
        "        self.pose = pose[:, 1:] if has_root else pose\n",
        "        self.pose = pose[:, :-1] if has_root else pose\n",
        ("tests/training/test_real_poses.py", "tests/training"),
        "RealPoseSampler drops the last joint instead of the global orientation",
    ),
    # ---- losses/silhouette.py ---------------------------------------------------------
    Mutant(
        "sil_margin_ignored", _L + "silhouette.py",
        "    beyond = _beyond((points - nearest_boundary).square().sum(-1), margin * pixel)\n",
        "    beyond = _beyond((points - nearest_boundary).square().sum(-1), 0.0)\n",
        LOSSES, "silhouette loss: the margin outside the mask pixels' centres is not granted",
    ),
    Mutant(
        "sil_padding_counted", _L + "silhouette.py",
        "penalty, eps) * weight\n",
        "penalty, eps)\n",
        LOSSES, "silhouette loss: the boundary's padding slots count as boundary pixels",
    ),
    Mutant(
        "sil_inside_points_pulled", _L + "silhouette.py",
        "    outside = (~inside & in_image & target.present[:, None]).to(points.dtype)\n",
        "    outside = (in_image & target.present[:, None]).to(points.dtype)\n",
        LOSSES, "silhouette loss: points inside the mask are pulled to its boundary too",
    ),
    Mutant(
        "sil_boundary_rows_for_columns", _L + "silhouette.py",
        "        boundary[image, slot, 0] = (col.to(dtype) + 0.5) * (2.0 / width) - 1.0\n"
        "        boundary[image, slot, 1] = (row.to(dtype) + 0.5) * (2.0 / height) - 1.0\n",
        "        boundary[image, slot, 1] = (col.to(dtype) + 0.5) * (2.0 / width) - 1.0\n"
        "        boundary[image, slot, 0] = (row.to(dtype) + 0.5) * (2.0 / height) - 1.0\n",
        LOSSES, "silhouette target: boundary pixels as (row, column) instead of (x, y)",
    ),
    # ---- losses/composite.py ----------------------------------------------------------
    Mutant(
        "composite_drops_texel_weight", _L + "composite.py",
        "lambda m, x: m(x.texture, x.visibility, x.group, x.texel_weight),",
        "lambda m, x: m(x.texture, x.visibility, x.group),",
        LOSSES, "TexturePoseLoss does not forward texel_weight (issue #17 bug 2)",
    ),
    Mutant(
        "composite_drops_extrinsics", _L + "composite.py",
        "lambda m, x: m(x.mesh_vertices, x.group, x.extrinsics_rotation, "
        "x.extrinsics_translation),",
        "lambda m, x: m(x.mesh_vertices, x.group),",
        LOSSES, "TexturePoseLoss does not forward the extrinsics to the mesh term",
    ),
    Mutant(
        "composite_drops_keypoint_confidence", _L + "composite.py",
        "lambda m, x: m(x.joints, x.keypoints, x.keypoint_confidence, x.camera),",
        "lambda m, x: m(x.joints, x.keypoints, None, x.camera),",
        LOSSES, "TexturePoseLoss drops the keypoint confidences",
    ),
    Mutant(
        "composite_drops_camera", _L + "composite.py",
        "lambda m, x: m(x.joints, x.keypoints, x.keypoint_confidence, x.camera),",
        "lambda m, x: m(x.joints[..., :2], x.keypoints, x.keypoint_confidence),",
        LOSSES, "TexturePoseLoss drops the camera (compares unprojected joints)",
    ),
    Mutant(
        "composite_drops_smpl_mask", _L + "composite.py",
        "lambda m, x: m(x.pred_rotmats, x.gt_rotmats, x.betas, x.gt_betas, x.smpl_mask),",
        "lambda m, x: m(x.pred_rotmats, x.gt_rotmats, x.betas, x.gt_betas),",
        LOSSES, "TexturePoseLoss drops the SMPL label mask",
    ),
    Mutant(
        "composite_drops_joints3d_confidence", _L + "composite.py",
        "m(x.pred_joints3d, x.gt_joints3d, x.joints3d_mask, x.joints3d_confidence),",
        "m(x.pred_joints3d, x.gt_joints3d, x.joints3d_mask),",
        LOSSES, "TexturePoseLoss drops the 3D joint confidences",
    ),
    Mutant(
        "composite_drops_vertices_mask", _L + "composite.py",
        "lambda m, x: m(x.pred_vertices, x.gt_vertices, x.vertices_mask),",
        "lambda m, x: m(x.pred_vertices, x.gt_vertices),",
        LOSSES, "TexturePoseLoss drops the vertex label mask",
    ),
    Mutant(
        "composite_total_unweighted", _L + "composite.py",
        "            total = sum(used[name] * value for name, value in terms.items())\n",
        "            total = sum(value for value in terms.values())\n",
        LOSSES, "TexturePoseLoss sums the terms without their weights",
    ),
    Mutant(
        "composite_weight_of_first_term", _L + "composite.py",
        "            used[name] = self.weights[name]\n",
        "            used[name] = next(iter(self.weights.values()))\n",
        LOSSES, "TexturePoseLoss applies one weight (the first term's) to every term",
    ),
    # ---- texture/mapper.py, atlas.py, visibility.py -----------------------------------
    Mutant(
        "mapper_align_corners_true", _T + "mapper.py",
        'images, grid[:, None], mode="bilinear", padding_mode="zeros", align_corners=False',
        'images, grid[:, None], mode="bilinear", padding_mode="zeros", align_corners=True',
        TEXTURE, "texture sampling with align_corners=True (half-pixel shift)",
    ),
    Mutant(
        "mapper_perspective_behind_camera", _T + "mapper.py",
        "            visible &= texel_screen[..., 2] > 0\n",
        "            visible &= texel_screen[..., 2] < 0\n",
        TEXTURE, "pinhole visibility keeps the texels behind the camera instead of in front",
    ),
    Mutant(
        "mapper_person_mask_inverted", _T + "mapper.py",
        "            visible &= _nearest(person_mask[:, 0].to(images.dtype), texel_screen) > 0.5\n",
        "            visible &= _nearest(person_mask[:, 0].to(images.dtype), texel_screen) < 0.5\n",
        TEXTURE, "person mask polarity inverted in the mapper (texels on the background)",
    ),
    Mutant(
        "mapper_pinhole_cosine_sign", _T + "mapper.py",
        "    return -(normal * F.normalize(cam_texels, dim=-1)).sum(-1)\n",
        "    return (normal * F.normalize(cam_texels, dim=-1)).sum(-1)\n",
        TEXTURE, "min_cos_angle with a pinhole camera: facing cosine's sign flipped (issue bug 6)",
    ),
    Mutant(
        "mapper_weak_cosine_sign", _T + "mapper.py",
        "        return -normal[..., 2]\n",
        "        return normal[..., 2]\n",
        TEXTURE, "min_cos_angle with a weak-perspective camera: facing cosine's sign flipped",
    ),
    Mutant(
        "mapper_cosine_threshold_reversed", _T + "mapper.py",
        "            visible &= cosine >= min_cos_angle\n",
        "            visible &= cosine <= min_cos_angle\n",
        TEXTURE, "min_cos_angle keeps the grazing texels and drops the facing ones",
    ),
    Mutant(
        "mapper_nearest_truncates", _T + "mapper.py",
        "    x = torch.floor(pixels[..., 0] + 0.5).long().clamp(0, width - 1)\n"
        "    y = torch.floor(pixels[..., 1] + 0.5).long().clamp(0, height - 1)\n",
        "    x = torch.floor(pixels[..., 0]).long().clamp(0, width - 1)\n"
        "    y = torch.floor(pixels[..., 1]).long().clamp(0, height - 1)\n",
        TEXTURE, "mask look-up truncates the pixel position instead of rounding to the nearest",
    ),
    Mutant(
        "mapper_erode_dilates", _T + "mapper.py",
        "            core = kornia.morphology.erosion(",
        "            core = kornia.morphology.dilation(",
        TEXTURE, "erode= dilates the silhouette (keeps texels outside it)",
    ),
    Mutant(
        "pinhole_frame_untransposed", "kornia_tpose/geometry/camera_model.py",
        "        return transform_points(self.pinhole.extrinsics, points)\n",
        "        extrinsics = self.pinhole.extrinsics\n"
        "        return points @ extrinsics[:, :3, :3] + extrinsics[:, None, :3, 3]\n",
        TEXTURE, "the pinhole camera frame (facing test, depth) uses R^T instead of R",
    ),
    Mutant(
        "atlas_uv_v_not_flipped", _T + "atlas.py",
        "    y = (1.0 - uv[..., 1]) * resolution - 0.5\n",
        "    y = uv[..., 1] * resolution - 0.5\n",
        TEXTURE, "UV atlas row 0 at v = 0 (the texture upside down)",
    ),
    Mutant(
        "visibility_depth_reversed", _T + "visibility.py",
        "    covered = depth < rows[2 * WINDOW:]\n",
        "    covered = depth > rows[2 * WINDOW:]\n",
        TEXTURE, "occlusion test: a face behind the texel hides it (depth comparison reversed)",
    ),
    Mutant(
        "visibility_tolerance_added", _T + "visibility.py",
        "    limit = points[:, 2].sub_(tolerance.index_select(0, view))\n",
        "    limit = points[:, 2].add_(tolerance.index_select(0, view))\n",
        TEXTURE, "occlusion depth tolerance added instead of subtracted (texels hide themselves)",
    ),
    Mutant(
        "visibility_edges_not_covered", _T + "visibility.py",
        "    covered &= wa + wb <= 1\n",
        "    covered &= wa + wb < 1\n",
        TEXTURE, "occlusion test: points on a face's edge are not covered",
    ),
    Mutant(
        "inside_image_full_pixel_band", _T + "visibility.py",
        "    return (u >= 0) & (u <= width - 1) & (v >= 0) & (v <= height - 1)\n",
        "    return (u >= -0.5) & (u <= width - 0.5) & (v >= -0.5) & (v <= height - 0.5)\n",
        TEXTURE, "inside_image accepts the outer half-pixel band (taps in the zero padding)",
    ),
    Mutant(
        "visibility_front_pass_winding", _T + "visibility.py",
        "        front=area < 0,  # the winding rule of front_facing()\n",
        "        front=area > 0,  # the winding rule of front_facing()\n",
        TEXTURE, "occlusion: the back-facing faces go in the first pass instead of the front ones",
        equivalent=True,
        reason="the two passes together test every face against every point no face has "
        "hidden yet, and the depth cull of the second pass is conservative: only the "
        "speed depends on which faces go first",
    ),
    Mutant(
        "fit_silhouette_all_vertices", _R + "fitting/fit.py",
        "cam.project(out.vertices.index_select(1, outline))\n",
        "cam.project(out.vertices)\n",
        FIT, "fit_frames' silhouette term ignores silhouette_points (every vertex)",
    ),
    # ---- training/lightning/module.py -------------------------------------------------
    Mutant(
        "module_spin_camera", _R + "lightning/module.py",
        "        camera = WeakPerspectiveCamera.from_vector(params.camera_vector)\n",
        '        camera = WeakPerspectiveCamera.from_vector(params.camera_vector, '
        'convention="spin")\n',
        MODULE, "the module decodes the regressor's camera in SPIN's convention (issue bug 3)",
    ),
    Mutant(
        "module_person_mask_inverted", _R + "lightning/module.py",
        "                mask = (batch.mask * present + (1 - present))[:, None]\n",
        "                mask = ((1 - batch.mask) * present + (1 - present))[:, None]\n",
        MODULE, "the module inverts the person mask (issue #17 bug 4)",
    ),
    Mutant(
        "module_missing_mask_hides_all", _R + "lightning/module.py",
        "                mask = (batch.mask * present + (1 - present))[:, None]\n",
        "                mask = (batch.mask * present)[:, None]\n",
        MODULE, "samples without a person mask get an empty one (no texel visible)",
    ),
    Mutant(
        "module_silhouette_ignores_has_mask", _R + "lightning/module.py",
        "                                                            present=batch.has_mask)\n",
        "                                                            present=None)\n",
        MODULE, "the module's silhouette term counts samples without a mask",
    ),
    Mutant(
        "module_keypoint_joints_ignored", _R + "lightning/module.py",
        "                joints = joints[:, list(cfg.keypoint_joints)]\n",
        "                joints = joints[:, : len(cfg.keypoint_joints)]\n",
        MODULE, "the module takes the first K joints instead of config.keypoint_joints",
    ),
    Mutant(
        "module_discriminator_gets_root", _R + "lightning/module.py",
        "            return out.rotmats[:, 1:], out.betas\n",
        "            return out.rotmats[:, :-1], out.betas\n",
        MODULE, "the adversarial prior scores the rotations with the root, without the last "
        "joint",
    ),
    Mutant(
        "module_adversarial_all_ignored", _R + "lightning/module.py",
        '        if self.config.adversarial_iterations == "final":\n',
        "        if True:\n",
        ("tests/training/test_adversarial_iterations.py", *MODULE),
        "adversarial_iterations='all' still scores the final estimate alone",
    ),
    Mutant(
        "module_smpl_mask_or", _R + "lightning/module.py",
        "            inputs.smpl_mask = batch.has_pose & batch.has_betas\n",
        "            inputs.smpl_mask = batch.has_pose | batch.has_betas\n",
        MODULE, "SMPL term on samples with a pose or betas label (instead of both)",
    ),
    Mutant(
        "module_joints3d_mask_dropped", _R + "lightning/module.py",
        "            inputs.joints3d_mask = batch.has_joints3d\n",
        "            inputs.joints3d_mask = None\n",
        MODULE, "3D joint term on every sample, labelled or not",
    ),
    Mutant(
        "module_validation_root_ignored", _R + "lightning/module.py",
        "                errors[members] = mpjpe(joints[members], gt[members], root=root,\n",
        "                errors[members] = mpjpe(joints[members], gt[members], root=None,\n",
        MODULE, "validation MPJPE (per-joint confidences) without root centring",
    ),
    Mutant(
        "module_validation_subset_any", _R + "lightning/module.py",
        "                subset = torch.nonzero(pattern).flatten().tolist()\n",
        "                subset = list(range(pattern.numel()))\n",
        MODULE, "validation MPJPE on every joint, the missing ones (confidence 0) too",
    ),
    Mutant(
        "module_mesh_not_root_relative", _R + "lightning/module.py",
        "            inputs.mesh_vertices = out.vertices - out.joints[:, :1]\n",
        "            inputs.mesh_vertices = out.vertices\n",
        MODULE, "multi-view mesh term on posed meshes not centred on their root joint",
    ),
    Mutant(
        "module_extrinsics_transposed", _R + "lightning/module.py",
        "            inputs.extrinsics_rotation = batch.extrinsics[:, :3, :3]\n",
        "            inputs.extrinsics_rotation = batch.extrinsics[:, :3, :3].transpose(1, 2)\n",
        MODULE, "multi-view mesh term with the views' rotations transposed (camera-to-world)",
    ),
    Mutant(
        "module_texture_pairs_ignored", _R + "lightning/module.py",
        "                    pairs=cfg.pairs, penalty=cfg.texture_penalty, "
        "photometric=cfg.photometric\n",
        "                    penalty=cfg.texture_penalty, photometric=cfg.photometric\n",
        MODULE, "the module's texture term ignores config.pairs",
    ),
    Mutant(
        "module_joints_root_ignored", _R + "lightning/module.py",
        '                "joints3d": Joints3dLoss(root=cfg.joints_root),\n',
        '                "joints3d": Joints3dLoss(),\n',
        MODULE, "the module's 3D joint term ignores config.joints_root",
    ),
    # ---- training/prior/adversarial.py ------------------------------------------------
    Mutant(
        "discriminator_step_fakes_as_reals", _R + "prior/adversarial.py",
        "    loss = lsgan_discriminator_loss(real_scores, fake_scores)\n",
        "    loss = lsgan_discriminator_loss(fake_scores, real_scores)\n",
        TRAINING, "the shared discriminator step passes fakes as reals (issue #17 bug 5)",
    ),
    Mutant(
        "discriminator_step_no_update", _R + "prior/adversarial.py",
        "    average_gradients(disc)\n    optimiser.step()\n",
        "    average_gradients(disc)\n",
        TRAINING, "the discriminator step never steps its optimiser",
    ),
    Mutant(
        "discriminator_gradients_not_averaged", _R + "prior/adversarial.py",
        "    loss.backward()\n    average_gradients(disc)\n",
        "    loss.backward()\n",
        ("tests/training/test_ddp.py", "tests/training"),
        "each DDP process steps its discriminator on its own gradients",
    ),
    # ---- training/data/sampler.py -----------------------------------------------------
    Mutant(
        "sampler_sliding_windows", _R + "data/sampler.py",
        "            for start in range(offset, len(idx) - k + 1, k):\n",
        "            for start in range(offset, len(idx) - k + 1):\n",
        SAMPLER, "sampler windows overlap (a stride of 1 frame instead of k)",
    ),
    Mutant(
        "sampler_drops_last_window", _R + "data/sampler.py",
        "            for start in range(offset, len(idx) - k + 1, k):\n",
        "            for start in range(offset, len(idx) - k, k):\n",
        SAMPLER, "sampler drops a group's last full window (off by one)",
    ),
    Mutant(
        "sampler_frames_not_sorted", _R + "data/sampler.py",
        "            sorted(idx, key=lambda i: frames[i]) for _, idx in sorted(members.items())\n",
        "            sorted(idx) for _, idx in sorted(members.items())\n",
        SAMPLER, "sampler windows follow dataset order, not frame numbers",
    ),
    Mutant(
        "sampler_len_ignores_drop_last", _R + "data/sampler.py",
        "        return full if (self.drop_last or rest == 0) else full + 1\n",
        "        return full if rest == 0 else full + 1\n",
        SAMPLER, "len(sampler) counts the dropped last batch",
    ),
    # ---- training/fitting/fit.py ------------------------------------------------------
    Mutant(
        "fit_person_mask_dropped", _R + "fitting/fit.py",
        "                maps = mapper(blurred, out.vertices, cam, person_mask=person_mask)\n",
        "                maps = mapper(blurred, out.vertices, cam)\n",
        FIT, "fit_frames does not pass the person mask to the mapper",
    ),
    Mutant(
        "fit_unblurred_between_visibility", _R + "fitting/fit.py",
        "                texture = mapper.sample(blurred, out.vertices, cam)\n",
        "                texture = mapper.sample(images, out.vertices, cam)\n",
        FIT, "fit_frames samples the unblurred images on the steps that reuse the visibility",
    ),
    Mutant(
        "fit_visibility_never_refreshed", _R + "fitting/fit.py",
        "                if (step - config.texture_start) % max(config.visibility_every, 1)"
        " == 0:\n",
        "                if step == config.texture_start:\n",
        FIT, "fit_frames computes the visibility once and never refreshes it",
    ),
    Mutant(
        "fit_keypoint_joints_ignored", _R + "fitting/fit.py",
        "            joints=out.joints[:, list(keypoint_joints)], camera=cam,\n",
        "            joints=out.joints[:, : len(keypoint_joints)], camera=cam,\n",
        FIT, "fit_frames reprojects the first K joints instead of keypoint_joints",
    ),
    Mutant(
        "fit_translation_unscaled", _R + "fitting/fit.py",
        "    trans = x_mean - scale[..., None] * p_mean\n",
        "    trans = x_mean - p_mean\n",
        FIT, "initial camera translation ignores the scale",
    ),
    Mutant(
        "fit_yaw_without_flip", _R + "fitting/fit.py",
        "    return flip @ axis_angle_to_rotmat(torch.stack([zero, yaw, zero], -1))\n",
        "    return axis_angle_to_rotmat(torch.stack([zero, yaw, zero], -1))\n",
        FIT, "initial orientation without the x-flip (the body upside down)",
    ),
    Mutant(
        "fit_shape_score_without_real_shapes", _R + "fitting/fit.py",
        "    shape = real is None or real.has_betas\n",
        "    shape = True\n",
        FIT, "the fit scores the shape on a pool without shapes",
    ),
    # ---- metrics ----------------------------------------------------------------------
    Mutant(
        "center_on_first_root_joint", _M + "mpjpe.py",
        "    return points - points[..., index, :].mean(dim=-2, keepdim=True)\n",
        "    return points - points[..., index[:1], :]\n",
        METRICS, "a multi-joint root centred on its first joint only (issue #17 bug 7)",
    ),
    Mutant(
        "mpjpe_rms", _M + "mpjpe.py",
        "    per_sample = 1000.0 * torch.linalg.vector_norm(pred - target, dim=-1).mean(dim=-1)\n",
        "    per_sample = 1000.0 * (pred - target).square().sum(-1).mean(-1).sqrt()\n",
        METRICS, "MPJPE as the root mean square of the joint errors",
    ),
    Mutant(
        "procrustes_no_reflection_fix", _M + "procrustes.py",
        "    sign = torch.where(torch.linalg.det(u @ vh) < 0, -1.0, 1.0).to(source.dtype)\n",
        "    sign = torch.where(torch.linalg.det(u @ vh) < 0, 1.0, 1.0).to(source.dtype)\n",
        METRICS, "Procrustes without the reflection fix (may return a reflection)",
    ),
    Mutant(
        "procrustes_scale_ignores_fix", _M + "procrustes.py",
        "                        (d * fix).sum(dim=1))\n",
        "                        d.sum(dim=1))\n",
        METRICS, "Procrustes scale from the singular values without the reflection sign",
    ),
    Mutant(
        "procrustes_collapsed_target", _M + "procrustes.py",
        "    positive = (variance > 0) & (spread > 0)\n",
        "    positive = variance > 0\n",
        METRICS, "Procrustes on a target collapsed to one point: no s = 0 stand-in",
    ),
    Mutant(
        "procrustes_unnormalised_variance", _M + "procrustes.py",
        "    variance = (x * x).sum(dim=(1, 2)) / count\n",
        "    variance = (x * x).sum(dim=(1, 2))\n",
        METRICS, "Procrustes scale: the source variance not divided by N",
    ),
    Mutant(
        "procrustes_translation_unscaled", _M + "procrustes.py",
        "    translation = mean_t[:, 0] - scale[:, None] * "
        "(rotation @ mean_s[:, 0, :, None])[..., 0]\n",
        "    translation = mean_t[:, 0] - (rotation @ mean_s[:, 0, :, None])[..., 0]\n",
        METRICS, "Procrustes translation ignores the scale",
    ),
    Mutant(
        "scale_align_target_norm", _M + "procrustes.py",
        "    norm = (source * source).sum(dim=(1, 2))\n",
        "    norm = (target * target).sum(dim=(1, 2))\n",
        METRICS, "N-MPJPE scale <x, y> / <y, y> instead of <x, y> / <x, x>",
    ),
    # ---- geometry/camera.py -----------------------------------------------------------
    Mutant(
        "camera_spin_divides", "kornia_tpose/geometry/camera.py",
        "            translation = scale[:, None] * translation\n",
        "            translation = translation / scale[:, None]\n",
        CAMERA, "from_vector(convention='spin') divides the translation by s, not multiplies",
    ),
    Mutant(
        "camera_pixels_no_half_offset", "kornia_tpose/geometry/camera.py",
        "    return (xy + 1) * half - 0.5\n",
        "    return (xy + 1) * half\n",
        CAMERA, "normalized_to_pixels without the half-pixel offset",
    ),
    Mutant(
        "camera_screen_no_half_offset", "kornia_tpose/geometry/camera.py",
        "        offset = torch.cat([(self.translation + 1) * half - 0.5, ones - 1], dim=1)\n",
        "        offset = torch.cat([(self.translation + 1) * half, ones - 1], dim=1)\n",
        CAMERA, "to_screen (visibility positions) without the half-pixel offset",
    ),
    Mutant(
        "camera_rotation_not_transposed", "kornia_tpose/geometry/camera.py",
        "    matrix = rotation.transpose(1, 2)[..., :2] * scale[:, None, None]\n",
        "    matrix = rotation[..., :2] * scale[:, None, None]\n",
        CAMERA, "weak-perspective projection applies R^T instead of R",
    ),
    Mutant(
        "camera_pinhole_square_fy", "kornia_tpose/geometry/camera.py",
        "        intrinsics[:, 1, 1] = f * height / width\n",
        "        intrinsics[:, 1, 1] = f\n",
        CAMERA, "to_pinhole uses fy = f on non-square images",
    ),
)


# ---- checking the list ------------------------------------------------------------------


def check_mutants(mutants: Sequence[Mutant], root: Path = ROOT) -> list[str]:
    """Problems with the list against the code under ``root`` (empty when it is valid)."""
    problems = []
    seen: set[str] = set()
    for m in mutants:
        if m.name in seen:
            problems.append(f"{m.name}: duplicate name")
        seen.add(m.name)
        if m.old == m.new:
            problems.append(f"{m.name}: old and new are the same")
        if m.equivalent and not m.reason:
            problems.append(f"{m.name}: equivalent=True needs a reason")
        path = root / m.file
        if not path.is_file():
            problems.append(f"{m.name}: no file {m.file}")
            continue
        count = path.read_text().count(m.old)
        if count != 1:
            problems.append(f"{m.name}: the old snippet occurs {count} times in {m.file} "
                            f"(expected once): {m.old.strip()[:70]!r}")
        for test in m.tests:
            if not (root / test).exists():
                problems.append(f"{m.name}: no test path {test}")
    return problems


# ---- the copy of the working tree -------------------------------------------------------


def make_copy(parent: Path, name: str) -> Path:
    """Copy the working tree into ``parent / name`` (no .git, venvs, build outputs, caches)."""
    dest = parent / name
    shutil.copytree(ROOT, dest, ignore=shutil.ignore_patterns(*IGNORED), symlinks=True)
    return dest


def child_env(copy: Path, threads: int) -> dict[str, str]:
    """The environment of a test run in ``copy``: its package first, no bytecode, N threads."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(copy) + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONDONTWRITEBYTECODE"] = "1"  # a restored file is never shadowed by a stale .pyc
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        env[var] = str(threads)
    env.pop("PYTEST_ADDOPTS", None)
    return env


@dataclass
class Run:
    """The outcome of one pytest run."""

    returncode: int | None  # None: timed out
    seconds: float
    output: str


def run_pytest(copy: Path, tests: Sequence[str], timeout: float, threads: int,
               extra: Sequence[str] = ()) -> Run:
    """``pytest -x -q -p no:cacheprovider TESTS`` in ``copy``, killed (group) at ``timeout``."""
    command = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
               *extra, *tests]
    start = time.perf_counter()
    proc = subprocess.Popen(command, cwd=copy, env=child_env(copy, threads),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        output, _ = proc.communicate(timeout=timeout)
        code: int | None = proc.returncode
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        output, _ = proc.communicate()
        code = None
    return Run(code, time.perf_counter() - start, output or "")


_PROBE = '''\
import os
import kornia_tpose


def test_imports_the_copy():
    here = os.path.realpath(os.path.dirname(os.path.dirname(__file__)))
    package = os.path.realpath(kornia_tpose.__file__)
    assert package.startswith(here + os.sep), (package, here)
'''


def check_imports_copy(copy: Path, threads: int) -> None:
    """Raise SystemExit unless pytest run in ``copy`` imports the copy's ``kornia_tpose``."""
    probe = copy / "tests" / "test_zz_mutation_probe.py"
    probe.write_text(_PROBE)
    try:
        run = run_pytest(copy, [str(probe.relative_to(copy))], 300, threads)
    finally:
        probe.unlink()
    if run.returncode != 0:
        print(run.output[-3000:])
        raise SystemExit("the tests run in the copy do not import the copy's kornia_tpose "
                         "(the editable install shadows it?); refusing to go on")


# ---- running the mutants ----------------------------------------------------------------


@dataclass
class Result:
    """What happened to one mutant."""

    name: str
    status: str  # killed, survived, timeout, error
    seconds: float
    killed_by: str = ""
    description: str = ""
    equivalent: bool = False
    reason: str = ""


def first_failure(output: str) -> str:
    """The first ``FAILED`` / ``ERROR`` line of pytest's summary (the test that killed it)."""
    for line in output.splitlines():
        if line.startswith(("FAILED ", "ERROR ")):
            return line.split(" - ")[0]
    return ""


def run_mutant(copy: Path, mutant: Mutant, timeout: float, threads: int) -> Result:
    """Write ``mutant`` into ``copy``, run its tests, restore the file."""
    path = copy / mutant.file
    original = path.read_text()
    if original.count(mutant.old) != 1:
        raise SystemExit(f"{mutant.name}: the old snippet no longer occurs once in the copy")
    path.write_text(original.replace(mutant.old, mutant.new))
    start = time.perf_counter()
    try:
        # One pytest run per test path, in the list's order, up to the first failure:
        # the most specific tests first (pytest itself would sort a file into its folder).
        for test in mutant.tests:
            left = timeout - (time.perf_counter() - start)
            run = run_pytest(copy, [test], max(left, 1.0), threads)
            if run.returncode != 0:
                break
    finally:
        path.write_text(original)
    run.seconds = time.perf_counter() - start
    if run.returncode is None:
        status, killer = "timeout", f"(over {timeout:.0f} s)"
    elif run.returncode == 0:
        status, killer = "survived", ""
    elif run.returncode in (1, 2):  # failures; errors in collection (2: e.g. a SyntaxError)
        status = "killed"
        killer = first_failure(run.output) or f"(pytest exit {run.returncode})"
    else:  # 3 internal error, 4 usage, 5 no tests collected: the entry is broken
        status, killer = "error", f"(pytest exit {run.returncode})"
        print(run.output[-2000:], file=sys.stderr)
    return Result(mutant.name, status, run.seconds, killer, mutant.description,
                  mutant.equivalent, mutant.reason)


def run_all(mutants: Sequence[Mutant], copies: Sequence[Path], timeout: float,
            threads: int) -> list[Result]:
    """Every mutant, on ``len(copies)`` workers (one copy each); results in list order."""
    free: queue.Queue[Path] = queue.Queue()
    for copy in copies:
        free.put(copy)
    lock = threading.Lock()
    done = [0]

    def one(mutant: Mutant) -> Result:
        copy = free.get()
        try:
            result = run_mutant(copy, mutant, timeout, threads)
        finally:
            free.put(copy)
        with lock:
            done[0] += 1
            print(f"[{done[0]:3d}/{len(mutants)}] {result.name:40s} {result.status:9s} "
                  f"{result.seconds:6.1f} s  {result.killed_by}", flush=True)
        return result

    with ThreadPoolExecutor(max_workers=len(copies)) as pool:
        return list(pool.map(one, mutants))


# ---- reporting --------------------------------------------------------------------------


def git_commit() -> str:
    """The short commit of the repository, with ``+dirty`` when tracked files differ."""
    def git(*args: str) -> str:
        out = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True)
        return out.stdout.strip() if out.returncode == 0 else ""

    commit = git("rev-parse", "--short", "HEAD") or "unknown"
    return commit + ("+dirty" if git("status", "--porcelain", "--untracked-files=no") else "")


@dataclass
class Summary:
    """The figure: counts over the non-equivalent mutants."""

    mutants: int
    equivalent: int
    killed: int
    timeout: int
    survived: int
    errors: int
    rate: float
    survivors: list[str] = field(default_factory=list)


def summarise(results: Sequence[Result]) -> Summary:
    """Count the statuses; the rate is survived over the non-equivalent mutants."""
    counted = [r for r in results if not r.equivalent]

    def count(status: str) -> int:
        return sum(r.status == status for r in counted)

    survived = count("survived")
    return Summary(
        mutants=len(counted), equivalent=len(results) - len(counted), killed=count("killed"),
        timeout=count("timeout"), survived=survived, errors=count("error"),
        rate=survived / len(counted) if counted else 0.0,
        survivors=[r.name for r in counted if r.status == "survived"],
    )


def format_report(results: Sequence[Result], summary: Summary) -> str:
    """The table, the rate, the survivors and the equivalent mutants, as text."""
    width = max([len(r.name) for r in results] + [6])
    lines = [f"{'mutant':{width}s}  {'status':9s}  {'seconds':>7s}  killed by", "-" * (width + 40)]
    for r in results:
        status = r.status + ("*" if r.equivalent else "")
        lines.append(f"{r.name:{width}s}  {status:9s}  {r.seconds:7.1f}  {r.killed_by}")
    lines.append("")
    lines.append(
        f"mutants: {summary.mutants} counted (+{summary.equivalent} equivalent, marked *), "
        f"killed {summary.killed}, timeout {summary.timeout}, survived {summary.survived}, "
        f"errors {summary.errors}"
    )
    lines.append(f"survival rate: {summary.survived}/{summary.mutants} = {100 * summary.rate:.1f}%")
    survivors = [r for r in results if r.status == "survived" and not r.equivalent]
    lines.append("survivors:" + ("" if survivors else " none"))
    lines.extend(f"  {r.name}: {r.description}" for r in survivors)
    equivalent = [r for r in results if r.equivalent]
    if equivalent:
        lines.append("equivalent (not counted):")
        for r in equivalent:
            note = "" if r.status == "survived" else f"  [{r.status}: not equivalent after all?]"
            lines.append(f"  {r.name}: {r.description}; {r.reason}{note}")
    return "\n".join(lines)


# ---- command line -----------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.mutation",
        description="Plant realistic bugs one at a time and report which the tests miss.",
    )
    parser.add_argument("--only", nargs="+", default=None, metavar="NAME",
                        help="run only these mutants")
    parser.add_argument("--list", action="store_true", help="check and list the mutants, exit")
    parser.add_argument("--json", default=None, metavar="PATH", help="also write the results")
    parser.add_argument("--jobs", type=int, default=1,
                        help="mutants run at once, each in its own copy (default 1)")
    parser.add_argument("--threads", type=int, default=1,
                        help="torch/OpenMP threads of each test run (default 1)")
    parser.add_argument("--timeout-factor", type=float, default=3.0,
                        help="a mutant's timeout: this times the baseline's duration (+60 s)")
    parser.add_argument("--max-rate", type=float, default=0.05,
                        help="exit 1 when the survival rate is above this (default 0.05)")
    parser.add_argument("--keep", action="store_true", help="keep the temporary copies")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    problems = check_mutants(MUTANTS)
    if problems:
        print("the mutant list does not match the code:", file=sys.stderr)
        for p in problems:
            print(f"  {p}", file=sys.stderr)
        return 2
    mutants = list(MUTANTS)
    if args.only:
        known = {m.name for m in MUTANTS}
        unknown = sorted(set(args.only) - known)
        if unknown:
            raise SystemExit(f"--only: unknown mutants {unknown}")
        mutants = [m for m in MUTANTS if m.name in set(args.only)]
    if args.list:
        for m in mutants:
            mark = "  [equivalent]" if m.equivalent else ""
            print(f"{m.name:40s} {m.file:42s} {m.description}{mark}")
        print(f"{len(mutants)} mutants ({sum(m.equivalent for m in mutants)} equivalent); "
              "every snippet occurs once")
        return 0
    if args.jobs < 1 or args.threads < 1:
        raise SystemExit("--jobs and --threads: expected positive ints")
    started = datetime.datetime.now().astimezone()
    commit = git_commit()
    print(f"date: {started:%Y-%m-%d %H:%M %Z}")
    print(f"cpu: {cpu_name()} ({os.cpu_count()} cores); {args.jobs} job(s) of "
          f"{args.threads} thread(s)")
    print(f"python {platform.python_version()}; commit {commit}")
    tests = sorted({t for m in mutants for t in m.tests})
    parent = Path(tempfile.mkdtemp(prefix="kornia_tpose_mutation_"))
    try:
        copies = [make_copy(parent, f"repo{k}") for k in range(args.jobs)]
        check_imports_copy(copies[0], args.threads)
        print(f"baseline: pytest {' '.join(tests)} ...", flush=True)
        base = run_pytest(copies[0], tests, 3600, args.threads)
        if base.returncode != 0:
            print(base.output[-4000:])
            print("the baseline tests fail without any mutation; refusing to go on",
                  file=sys.stderr)
            return 2
        timeout = args.timeout_factor * base.seconds + 60
        print(f"baseline passed in {base.seconds:.1f} s; timeout per mutant {timeout:.0f} s",
              flush=True)
        results = run_all(mutants, copies, timeout, args.threads)
    finally:
        if args.keep:
            print(f"copies kept in {parent}")
        else:
            shutil.rmtree(parent, ignore_errors=True)
    summary = summarise(results)
    elapsed = (datetime.datetime.now().astimezone() - started).total_seconds()
    print()
    print(format_report(results, summary))
    print(f"total {elapsed / 60:.1f} min")
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        payload = {
            "date": started.isoformat(timespec="seconds"), "commit": commit,
            "cpu": cpu_name(), "cores": os.cpu_count(), "jobs": args.jobs,
            "threads": args.threads, "python": platform.python_version(),
            "baseline_seconds": base.seconds, "timeout_seconds": timeout,
            "summary": asdict(summary), "results": [asdict(r) for r in results],
        }
        path.write_text(json.dumps(payload, indent=2) + "\n")
        print(f"wrote {path}")
    return 0 if summary.rate <= args.max_rate else 1


if __name__ == "__main__":
    raise SystemExit(main())
