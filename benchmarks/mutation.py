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
# The tests of one pipeline only: a mutant of what both share (training/loss_inputs.py) is
# planted twice, so that each pipeline's own tests are shown to see it.
MODULE_ONLY = ("tests/training/test_wiring_module.py", "tests/training/test_module.py")
FIT_ONLY = ("tests/training/test_wiring_fit.py", "tests/training/test_fit.py",
            "tests/training/test_depth_search_objective.py")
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

# The body layer, the kernels and the geometry helpers.
_B = "kornia_tpose/body/"
_K = "kornia_tpose/kernels/"
_G = "kornia_tpose/geometry/"

BODY_LBS = ("tests/body/test_tree_dtype_and_regressors.py", "tests/body/test_lbs.py",
            "tests/body/test_smpl.py", "tests/reference/test_body.py")
BODY_SMPL = ("tests/body/test_tree_dtype_and_regressors.py", "tests/body/test_smpl.py",
             "tests/body/test_smplx_habits.py", "tests/reference/test_body.py",
             "tests/body/test_lbs.py")
BODY_POSE = ("tests/body/test_tree_dtype_and_regressors.py", "tests/body/test_pose_hostile.py",
             "tests/body/test_smplx_habits.py", "tests/body/test_smpl.py",
             "tests/body/test_anny_body.py")
BODY_ANNY = ("tests/body/test_tree_dtype_and_regressors.py", "tests/body/test_anny_tree.py",
             "tests/body/test_anny_body.py", "tests/reference/test_anny.py")
BODY_JOINTS = ("tests/body/test_tree_dtype_and_regressors.py", "tests/body/test_joints.py",
               "tests/body/test_smplx_habits.py", "tests/body/test_smpl.py")
KERNELS = ("tests/kernels/test_cache_and_dispatch.py", "tests/kernels",
           "tests/body/test_lbs.py", "tests/body/test_smpl.py")
KERNELS_OCCLUSION = ("tests/kernels/test_cache_and_dispatch.py",
                     "tests/kernels/test_occlusion.py",
                     "tests/kernels/test_wrapper_checks.py",
                     "tests/texture/test_visibility.py")
GEOMETRY = ("tests/geometry/test_geometry_checks.py", "tests/geometry",
            "tests/reference/test_geometry.py")
CAMERA_MODEL = ("tests/geometry/test_geometry_checks.py", "tests/geometry",
                "tests/texture/test_visibility.py", "tests/render")
KERNELS_PARALLEL = ("tests/kernels/test_cache_and_dispatch.py",
                    "tests/kernels/test_parallel.py", "tests/kernels")

# The models, the renderer, the segmentation metrics and the training data.
_MOD = "kornia_tpose/models/"
_REN = "kornia_tpose/render/"
_SEG = "kornia_tpose/metrics/segmentation.py"
_DAT = "kornia_tpose/training/data/"
_SYN = "kornia_tpose/training/synthetic/"

MODELS = ("tests/models/test_data_flow.py", "tests/models")
RENDER = ("tests/render/test_smooth_shading.py", "tests/render", "tests/reference/test_render.py",
          "kornia_tpose/render")
SEGMENTATION = ("tests/metrics/test_segmentation.py", "tests/metrics",
                "tests/reference/test_metrics.py", "kornia_tpose/metrics/segmentation.py")
SPIN = ("tests/training/test_data_conventions.py", "tests/training/test_spin_data.py",
        "kornia_tpose/training/data")
SPIN_GROUPS = ("tests/training/test_spin_groups.py", "tests/training/test_spin_data.py",
               "kornia_tpose/training/data")
FOLDER = ("tests/training/test_data_conventions.py", "tests/training/test_folder.py",
          "kornia_tpose/training/data")
IMAGE_FILES = ("tests/training/test_data_conventions.py", "tests/training/test_image_files.py",
               "tests/training/test_folder.py", "kornia_tpose/training/data")
DATASET = ("tests/training/test_data_conventions.py", "tests/training/test_dataset.py",
           "tests/training/test_spin_data.py", "kornia_tpose/training/data")
SYNTHETIC = ("tests/training/test_data_conventions.py", "tests/training/test_synthetic_data.py",
             "tests/training/test_motion.py", "kornia_tpose/training/synthetic")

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
        "    return reduce_loss(numerator, reduction, weight=denominator * texture.shape[1])\n",
        "    return (numerator / (denominator * texture.shape[1]).clamp_min(1e-12)).mean()\n",
        LOSSES, "texture loss: mean of per-pair means instead of pooling the co-visible texels",
    ),
    Mutant(
        "tc_no_channel_normalisation", _L + "texture_consistency.py",
        "weight=denominator * texture.shape[1])\n",
        "weight=denominator)\n",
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
        "    return reduce_loss(residual, reduction, weight=1.0)\n",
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
        "    return pairwise_penalty(betas, group, pairs=pairs, penalty=penalty, eps=eps,\n",
        '    return pairwise_penalty(betas, group, pairs="all", penalty=penalty, eps=eps,\n',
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
        "    return reduce_loss(conf * per_keypoint, reduction, weight=conf)\n",
        "    return reduce_loss(conf * per_keypoint, reduction, weight=torch.ones_like(conf))\n",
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
        "    real, fake = (real_scores - 1.0) ** 2, fake_scores**2\n",
        "    real, fake = real_scores**2, (fake_scores - 1.0) ** 2\n",
        LOSSES, "LSGAN discriminator loss: real pushed to 0 and fake to 1",
    ),
    Mutant(
        "lsgan_generator_target_zero", _L + "adversarial.py",
        "    return reduce_loss((fake_scores - 1.0) ** 2, reduction)\n",
        "    return reduce_loss(fake_scores**2, reduction)\n",
        LOSSES, "LSGAN generator loss pushes the fakes' scores to 0 (the fake target)",
    ),
    Mutant(
        "lsgan_mean_over_discriminators", _L + "adversarial.py",
        "    return (_mean_over_batch(real) + _mean_over_batch(fake)).sum()\n",
        "    return (_mean_over_batch(real) + _mean_over_batch(fake)).mean()\n",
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
        '_same("texture", "visibility", "group", "texel_weight"),',
        '_same("texture", "visibility", "group"),',
        LOSSES, "TexturePoseLoss does not forward texel_weight (issue #17 bug 2)",
    ),
    Mutant(
        "composite_drops_extrinsics", _L + "composite.py",
        '("rotation", "extrinsics_rotation"), ("translation", "extrinsics_translation")),',
        "),",
        LOSSES, "TexturePoseLoss does not forward the extrinsics to the mesh term",
    ),
    Mutant(
        "composite_drops_keypoint_confidence", _L + "composite.py",
        '("confidence", "keypoint_confidence"), ("camera", "camera")),',
        '("confidence", "smpl_mask"), ("camera", "camera")),',
        LOSSES, "TexturePoseLoss passes another (unset) field as the keypoint confidences",
    ),
    Mutant(
        "composite_drops_camera", _L + "composite.py",
        '("confidence", "keypoint_confidence"), ("camera", "camera")),',
        '("confidence", "keypoint_confidence")),',
        LOSSES, "TexturePoseLoss drops the camera (compares unprojected joints)",
    ),
    Mutant(
        "composite_drops_smpl_mask", _L + "composite.py",
        '("gt_betas", "gt_betas"), ("mask", "smpl_mask")),',
        '("gt_betas", "gt_betas")),',
        LOSSES, "TexturePoseLoss drops the SMPL label mask",
    ),
    Mutant(
        "composite_drops_joints3d_confidence", _L + "composite.py",
        '("mask", "joints3d_mask"), ("confidence", "joints3d_confidence")),',
        '("mask", "joints3d_mask")),',
        LOSSES, "TexturePoseLoss drops the 3D joint confidences",
    ),
    Mutant(
        "composite_drops_vertices_mask", _L + "composite.py",
        '(*_same("pred_vertices", "gt_vertices"), ("mask", "vertices_mask")),',
        '_same("pred_vertices", "gt_vertices"),',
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
        "        used = {name: self.weights[name] for name in terms}\n",
        "        used = {name: next(iter(self.weights.values())) for name in terms}\n",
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
        "mapper_absent_person_mask_read", _T + "mapper.py",
        "    return torch.where(present[:, None, None, None], person_mask,\n",
        "    return torch.where(present[:, None, None, None] | True, person_mask,\n",
        TEXTURE, "the mapper masks frames that have no person mask (person_mask_present "
        "ignored: they lose every texel)",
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
    # ---- training/loss_inputs.py (shared by the module and the fit) ------------------
    *(
        Mutant(
            f"loss_inputs_silhouette_all_vertices_{who}", _R + "loss_inputs.py",
            "camera.project(out.vertices.index_select(1, outline))\n",
            "camera.project(out.vertices)\n",
            tests, f"the silhouette term ignores silhouette_points (every vertex), {who} tests",
        )
        for who, tests in (("module", MODULE_ONLY), ("fit", FIT_ONLY))
    ),
    *(
        Mutant(
            f"loss_inputs_keypoint_joints_ignored_{who}", _R + "loss_inputs.py",
            "            joints = joints[:, list(keypoint_joints)]\n",
            "            joints = joints[:, : len(keypoint_joints)]\n",
            tests, f"the first K joints reprojected instead of keypoint_joints, {who} tests",
        )
        for who, tests in (("module", MODULE_ONLY), ("fit", FIT_ONLY))
    ),
    *(
        Mutant(
            f"loss_inputs_mesh_not_root_relative_{who}", _R + "loss_inputs.py",
            "        inputs.mesh_vertices = out.vertices - out.joints[:, :1]\n",
            "        inputs.mesh_vertices = out.vertices\n",
            tests, f"multi-view mesh term on posed meshes not centred on their root joint, "
            f"{who} tests",
        )
        for who, tests in (("module", MODULE_ONLY), ("fit", FIT_ONLY))
    ),
    *(
        Mutant(
            f"loss_inputs_camera_scale_dropped_{who}", _R + "loss_inputs.py",
            "                        camera_scale=camera.scale)\n",
            "                        camera_scale=None)\n",
            tests, f"the camera-scale term is skipped (a positive weight silently ignored), "
            f"{who} tests",
        )
        for who, tests in (("module", ("tests/training/test_own_regressor.py", *MODULE_ONLY)),
                           ("fit", FIT_ONLY))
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
        "            maps = self.mapper(images, out.vertices, camera, person_mask=batch.mask,\n",
        "            maps = self.mapper(images, out.vertices, camera, "
        "person_mask=1 - batch.mask,\n",
        MODULE, "the module inverts the person mask (issue #17 bug 4)",
    ),
    Mutant(
        "module_missing_mask_hides_all", _R + "lightning/module.py",
        "                               person_mask_present=batch.has_mask)\n",
        "                               person_mask_present=None)\n",
        MODULE, "samples without a person mask get an empty one (no texel visible)",
    ),
    Mutant(
        "module_silhouette_ignores_has_mask", _R + "lightning/module.py",
        "            silhouette = SilhouetteTarget.from_masks(batch.mask[:, None], "
        "present=batch.has_mask)\n",
        "            silhouette = SilhouetteTarget.from_masks(batch.mask[:, None], "
        "present=None)\n",
        MODULE, "the module's silhouette term counts samples without a mask",
    ),
    Mutant(
        "module_keypoint_joints_ignored", _R + "lightning/module.py",
        "            keypoint_joints=cfg.keypoint_joints, silhouette=silhouette, "
        "outline=outline)\n",
        "            keypoint_joints=None, silhouette=silhouette, outline=outline)\n",
        MODULE, "the module reprojects every joint instead of config.keypoint_joints",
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
        "            errors = mpjpe(joints, gt, root=root, confidence=valid, reduction=\"none\")\n",
        "            errors = mpjpe(joints, gt, root=None, confidence=valid, reduction=\"none\")\n",
        MODULE, "validation MPJPE (per-joint confidences) without root centring",
    ),
    Mutant(
        "module_validation_subset_any", _R + "lightning/module.py",
        "            errors = mpjpe(joints, gt, root=root, confidence=valid, reduction=\"none\")\n",
        "            errors = mpjpe(joints, gt, root=root, confidence=torch.ones_like(valid), "
        "reduction=\"none\")\n",
        MODULE, "validation MPJPE on every joint, the missing ones (confidence 0) too",
    ),
    Mutant(
        "mpjpe_confidence_ignored", _M + "mpjpe.py",
        "    if bool(mask.all()):\n        return _aligned_errors(pred, target, alignment)\n",
        "    if True:\n        return _aligned_errors(pred, target, alignment)\n",
        METRICS, "joint metrics score the joints of confidence 0 too",
    ),
    Mutant(
        "module_extrinsics_transposed", _R + "lightning/module.py",
        "            rotation = batch.extrinsics[:, :3, :3]  # calibrated views\n",
        "            rotation = batch.extrinsics[:, :3, :3].transpose(1, 2)  # calibrated views\n",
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
        "[sorted(members[gid], key=lambda i: frames[i]) for gid in ranked]",
        "[sorted(members[gid]) for gid in ranked]",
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
        "            keypoint_joints=self.keypoint_joints, silhouette=self.silhouette,\n",
        "            keypoint_joints=None, silhouette=self.silhouette,\n",
        FIT, "fit_frames reprojects every joint instead of keypoint_joints",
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
        "    return points - _centroid(points[..., index, :])  # exact where the root joints "
        "coincide\n",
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
    # ---- body/lbs.py ---------------------------------------------------------
    Mutant(
        "lbs_pose_features_transposed", _B + "lbs.py",
        "    return (rotmats[:, 1:] - eye).reshape(",
        "    return (rotmats[:, 1:].transpose(-1, -2) - eye).reshape(",
        BODY_LBS, "pose-blend-shape features from R^T - I instead of R - I",
    ),
    Mutant(
        "lbs_joints_root_untransposed", _B + "lbs.py",
        "    joints = canonical_joints @ root_r.transpose(-1, -2) + offset[:, None]\n",
        "    joints = canonical_joints @ root_r + offset[:, None]\n",
        BODY_LBS, "posed joints rotated by R0^T (vertices by R0)",
    ),
    Mutant(
        "lbs_canonical_chain_through_root", _B + "lbs.py",
        "    up = [j if p < 0 or (canonical and p == 0) else p for p in parents]\n",
        "    up = [j if p < 0 else p for p in parents]\n",
        BODY_LBS, "the canonical chain still composes every joint with the root's",
        equivalent=True,
        reason="the canonical root's columns are [I | 0] exactly, and composing with them (1 * "
               "x + 0 * y + 0 * z, + 0) gives the same values bit for bit: one pointer-jumping "
               "step more, the same transforms",
    ),
    Mutant(
        "lbs_tree_order_not_inverted", _B + "lbs.py",
        "    return tuple(levels), (None if order == list(range(len(order))) else "
        "tuple(inverse))\n",
        "    return tuple(levels), (None if order == list(range(len(order))) else "
        "tuple(order))\n",
        BODY_LBS, "tree_levels returns the level order, not its inverse permutation",
    ),
    # ---- body/smpl.py --------------------------------------------------------
    Mutant(
        "smpl_template_read_as_float32", _B + "smpl.py",
        "        v_template = _tensor(v_template, torch.float64)\n",
        "        v_template = _tensor(v_template, torch.float32)\n",
        BODY_SMPL, "the template rounded to float32 on the way to a float64 model",
    ),
    Mutant(
        "smpl_weights_read_as_float32", _B + "smpl.py",
        "        weights = _tensor(lbs_weights, torch.float64)\n",
        "        weights = _tensor(lbs_weights, torch.float32)\n",
        BODY_SMPL, "the skinning weights rounded to float32 for a float64 model",
    ),
    Mutant(
        "smpl_extra_regressor_float32", _B + "smpl.py",
        "        matrix = _tensor(regressor, "
        "self.v_template.dtype).to(self.v_template.device)\n",
        "        matrix = _tensor(regressor, torch.float32).to(self.v_template.device)\n",
        BODY_SMPL, "add_joint_regressor keeps a float32 copy for a float64 model",
    ),
    Mutant(
        "smpl_root_parent_not_reset", _B + "smpl.py",
        "        parents = parents.clone()\n"
        "        parents[0] = -1\n",
        "        parents = parents.clone()\n",
        BODY_SMPL, "the official kintree root (2**32 - 1) is not mapped to -1",
    ),
    Mutant(
        "smpl_vertex_joint_id_bound", _B + "smpl.py",
        "        if not is_index(index) or not 0 <= index < num_vertices:\n",
        "        if not is_index(index) or not 0 <= index <= num_vertices:\n",
        BODY_SMPL, "vertex_joints accepts the vertex index N (one past the mesh)",
    ),
    Mutant(
        "smpl_canonical_vertex_joints_posed", _B + "smpl.py",
        "                [out.canonical_joints, out.canonical_vertices.index_select(1, ids)], "
        "dim=1)\n",
        "                [out.canonical_joints, out.vertices.index_select(1, ids)], dim=1)\n",
        BODY_SMPL, "canonical vertex joints taken from the posed vertices",
    ),
    # ---- body/pose.py --------------------------------------------------------
    Mutant(
        "pose_smplx_keywords_ignore_rot6d_layout", _B + "pose.py",
        "    return pose_to_rotmat(part, pose_type, count, name, rot6d_layout",
        "    return pose_to_rotmat(part, pose_type, count, name",
        BODY_POSE, "global_orient / body_pose ignore rot6d_layout (always interleaved)",
    ),
    # ---- body/anny/lbs.py ----------------------------------------------------
    Mutant(
        "anny_hands_do_not_follow_wrists", _B + "anny/lbs.py",
        "    for j, source in TPOSE_FOLLOW:\n"
        "        slots[j] = slots[source]\n",
        "",
        BODY_ANNY, "the hands keep the identity T-pose offset (fingers bent off the palm)",
    ),
    # ---- body/anny/joints.py -------------------------------------------------
    Mutant(
        "anny_h36m_spine_from_smpl_pelvis", _B + "anny/joints.py",
        "spine=0.5 * (pelvis + row[\"neck\"]),",
        "spine=0.5 * (row[\"pelvis\"] + row[\"neck\"]),",
        BODY_ANNY, "Anny's h36m17 spine from SMPL's pelvis joint, not the mid-hip",
    ),
    Mutant(
        "anny_h36m_thorax_spine3", _B + "anny/joints.py",
        "thorax=row[\"neck\"],",
        "thorax=row[\"spine3\"],",
        BODY_ANNY, "Anny's h36m17 thorax at SMPL's spine3, not its neck",
    ),
    # ---- body/joints.py ------------------------------------------------------
    Mutant(
        "h36m_from_smpl_spine_rows", _B + "joints.py",
        "(8,), (3, 6), (9, 12),",
        "(8,), (6, 9), (9, 12),",
        BODY_JOINTS, "approximate H36M spine from spine2/spine3 instead of spine1/spine2",
    ),
    # ---- kernels/cache.py ----------------------------------------------------
    Mutant(
        "cache_clear_keeps_slots", _K + "cache.py",
        "        self._packs.clear()\n"
        "        self._skinning = FusedSkinning()\n",
        "        self._packs.clear()\n",
        KERNELS, "KernelCache.clear keeps the native kernel's slots",
    ),
    # ---- kernels/_native.py --------------------------------------------------
    Mutant(
        "native_slots_key_without_version", _K + "_native.py",
        "        key = (lbs_weights.data_ptr(), lbs_weights._version, "
        "tuple(lbs_weights.shape),\n",
        "        key = (lbs_weights.data_ptr(), tuple(lbs_weights.shape),\n",
        KERNELS, "native slots not remade after an in-place write of the weights",
    ),
    Mutant(
        "native_accepts_mixed_dtypes", _K + "_native.py",
        "        if not all(t.dtype == dtype and t.device.type == \"cpu\"\n",
        "        if not all(t.device.type == \"cpu\"\n",
        KERNELS, "the native kernel takes inputs of mixed dtypes (reads raw memory)",
    ),
    Mutant(
        "native_v_posed_not_contiguous", _K + "_native.py",
        "        flat, v_posed = inputs.flat.detach(), inputs.v_posed.detach().contiguous()\n",
        "        flat, v_posed = inputs.flat.detach(), inputs.v_posed.detach()\n",
        KERNELS, "the native kernel reads strided (B, 3, N) vertices as contiguous",
    ),
    # ---- kernels/cache.py ----------------------------------------------------
    Mutant(
        "cache_basis_kept_for_weight_sums_requiring_grad", _K + "cache.py",
        "        if weight_sums.requires_grad or weight_sums.is_inference() or "
        "capture_active():\n",
        "        if weight_sums.is_inference() or capture_active():\n",
        KERNELS, "the kept (detached) offset basis serves weight_sums that need a grad",
    ),
    # ---- kernels/_packed.py --------------------------------------------------
    Mutant(
        "packs_not_tied_to_the_tensor", _K + "_packed.py",
        "            if entry is not None and entry[0]() is matrix and entry[1] == key:\n",
        "            if entry is not None and entry[1] == key:\n",
        KERNELS, "MKL pack reused for another tensor at the same address",
    ),
    Mutant(
        "packs_for_a_matrix_that_requires_grad", _K + "_packed.py",
        "        and not matrix.requires_grad\n",
        "",
        KERNELS, "packed product for a matrix that requires grad (its grad lost)",
    ),
    Mutant(
        "panels_not_tied_to_the_tensor", _K + "_packed.py",
        "            if entry is None or entry[0]() is not matrix or entry[1] != key:\n",
        "            if entry is None or entry[1] != key:\n",
        KERNELS, "native panels reused for another tensor at the same address",
    ),
    Mutant(
        "panels_not_remade_after_an_in_place_change", _K + "_packed.py",
        "            if entry is None or entry[0]() is not matrix or entry[1] != key:\n",
        "            if entry is None or entry[0]() is not matrix:\n",
        KERNELS, "native panels kept after the matrix changed in place (stale values)",
    ),
    Mutant(
        "panels_read_a_strided_batch_as_contiguous", _K + "_packed.py",
        "        x = x.contiguous()\n",
        "",
        KERNELS, "the native panel product reads a transposed batch's memory as (B, K)",
    ),
    # ---- kernels/_dense.py ---------------------------------------------------
    Mutant(
        "fused_backward_drops_canonical_grad", _K + "_dense.py",
        "            grad = place[0] if grad is None else grad + place[0]\n",
        "            grad = place[0]\n",
        KERNELS, "native path's backward drops the canonical output's gradient",
    ),
    Mutant(
        "native_backward_with_weight_gradients", _K + "_dense.py",
        "            if not torch.is_grad_enabled() and not needs[1]:",
        "            if not torch.is_grad_enabled():",
        KERNELS, "the kernel's backward (no weight gradient) runs where the weights need one",
    ),
    Mutant(
        "native_backward_vertices_unasked", _K + "_dense.py",
        "native = ctx.fused.backward(flat, ctx.slots, vertices, grad, needs[2])",
        "native = ctx.fused.backward(flat, ctx.slots, vertices, grad, False)",
        KERNELS, "the kernel's backward leaves out the rest vertices' gradient",
    ),
    # ---- kernels/occlusion.py ------------------------------------------------
    Mutant(
        "occlusion_mixed_dtypes_to_kernel", _K + "occlusion.py",
        "        or any(t.dtype != texel_screen.dtype or t.device.type != \"cpu\"\n",
        "        or any(t.device.type != \"cpu\"\n",
        KERNELS_OCCLUSION, "occlusion kernel takes float32 and float64 inputs mixed",
    ),
    # ---- kernels/parallel.py -------------------------------------------------
    Mutant(
        "run_chunks_errors_swallowed", _K + "parallel.py",
        "        for done in [pool.submit(work, chunk) for chunk in chunks]:\n"
        "            done.result()\n",
        "        for chunk in chunks:\n"
        "            pool.submit(work, chunk)\n",
        KERNELS_PARALLEL, "run_chunks does not raise a chunk's error",
    ),
    # ---- geometry/rotations.py -----------------------------------------------
    Mutant(
        "axis_angle_eps_instead_of_tiny", _G + "rotations.py",
        "    angle = (r * r).sum(0).add_(torch.finfo(r.dtype).tiny).sqrt()\n",
        "    angle = (r * r).sum(0).add_(torch.finfo(r.dtype).eps).sqrt()\n",
        GEOMETRY, "Rodrigues' angle regularised with eps, not tiny (small angles off)",
    ),
    # ---- geometry/transforms.py ----------------------------------------------
    Mutant(
        "rigid_translation_dtype_unchecked", _G + "transforms.py",
        "    check_floating(translation, names[1], rotation.dtype)\n",
        "    check_floating(translation, names[1])\n",
        GEOMETRY, "a translation of another dtype than the rotation is accepted",
    ),
    # ---- geometry/camera_model.py --------------------------------------------
    Mutant(
        "pinhole_extrinsics_rotation_unchecked", _G + "camera_model.py",
        "        check_rotation(extrinsics[:, :3, :3], f\"{name}.extrinsics[:, :3, :3]\")\n",
        "",
        CAMERA_MODEL, "check_values accepts pinhole extrinsics that are no rotation",
    ),
    Mutant(
        "pinhole_zero_focal_accepted", _G + "camera_model.py",
        "        if bool((focal <= 0).any()):\n",
        "        if bool((focal < 0).any()):\n",
        CAMERA_MODEL, "check_values accepts a zero focal length",
    ),
    # ---- models/regressor.py -----------------------------------------------------
    Mutant(
        "ief_no_feedback", _MOD + "regressor.py",
        "            hidden = self.fc(torch.cat([features, params], dim=1))\n",
        "            hidden = self.fc(torch.cat([features, self.init_params.to(features.dtype)"
        ".expand(features.shape[0], -1)], dim=1))\n",
        MODELS + (_MOD + "regressor.py",),
        "IEF: every iteration sees the mean parameters, not the current estimate",
    ),
    Mutant(
        "ief_zero_start", _MOD + "regressor.py",
        "        params = self.init_params.to(features.dtype).expand(features.shape[0], -1)\n",
        "        params = torch.zeros_like(self.init_params, dtype=features.dtype)"
        ".expand(features.shape[0], -1)\n",
        MODELS + (_MOD + "regressor.py",),
        "IEF starts from zeros instead of the mean parameters",
    ),
    Mutant(
        "ief_custom_mean_ignored", _MOD + "regressor.py",
        '        self.register_buffer("init_params", mean.vector("rot6d", "interleaved").float('
        '))\n',
        '        self.register_buffer("init_params", MeanParameters.default(num_joints, num_betas)'
        '.vector("rot6d", "interleaved").float())\n',
        MODELS + (_MOD + "regressor.py",),
        "IEFHead ignores the mean parameters it is given (starts from the default)",
    ),
    Mutant(
        "ief_mean_rot6d_columns", _MOD + "regressor.py",
        '        self.register_buffer("init_params", mean.vector("rot6d", "interleaved").float('
        '))\n',
        '        self.register_buffer("init_params", mean.vector("rot6d", "columns").float())\n',
        MODELS + (_MOD + "regressor.py",),
        "IEF's mean pose in the 'columns' 6D layout, read back as 'interleaved'",
    ),
    Mutant(
        "ief_decoders_swapped", _MOD + "regressor.py",
        "[self.dec_pose(hidden), self.dec_betas(hidden), self.dec_camera(hidden)]",
        "[self.dec_pose(hidden), self.dec_camera(hidden), self.dec_betas(hidden)]",
        MODELS + (_MOD + "regressor.py",),
        "IEF: the camera decoder's delta added to the first betas (and vice versa)",
    ),
    Mutant(
        "ief_camera_last_three", _MOD + "regressor.py",
        "params[:, j6 : j6 + num_betas], params[:, j6 + num_betas :]\n",
        "params[:, j6 : j6 + num_betas], params[:, -3:]\n",
        MODELS + (_MOD + "regressor.py",),
        "the camera sliced as the last three parameters",
        equivalent=True,
        reason="decode_parameters checks params is (B, 6J + K + 3) = [pose, betas, camera] "
               "first, so its last three entries are the camera's",
    ),
    Mutant(
        "ief_rotmats_columns", _MOD + "regressor.py",
        "    rotmats = rot6d_to_rotmat(rot6d, name=",
        '    rotmats = rot6d_to_rotmat(rot6d, "columns", name=',
        MODELS + (_MOD + "regressor.py",),
        "RegressorOutput.rotmats decoded from the 6D rotations in the wrong layout",
    ),
    Mutant(
        "ief_history_before_update", _MOD + "regressor.py",
        "            params = params + delta\n            history.append(params)\n",
        "            history.append(params)\n            params = params + delta\n",
        MODELS + (_MOD + "regressor.py",),
        "IEF's iterations list holds the estimate before each update (the mean first)",
    ),
    Mutant(
        "mean_camera_convention_ignored", _MOD + "regressor.py",
        "        return WeakPerspectiveCamera.from_vector(self.camera[None]).to_vector("
        "convention)[0]\n",
        '        return WeakPerspectiveCamera.from_vector(self.camera[None]).to_vector('
        '"paper")[0]\n',
        MODELS + (_MOD + "regressor.py",),
        "MeanParameters.camera_vector ignores the convention asked for",
    ),
    # ---- models/discriminator.py -------------------------------------------------
    Mutant(
        "disc_joint_weight_shared", _MOD + "discriminator.py",
        "        per_joint = (embed * self.joint_weight).sum(-1) + self.joint_bias\n",
        "        per_joint = (embed * self.joint_weight[0]).sum(-1) + self.joint_bias\n",
        MODELS + (_MOD + "discriminator.py",),
        "discriminator: every joint scored with the first joint's output weights",
    ),
    Mutant(
        "disc_heads_swapped", _MOD + "discriminator.py",
        "        return torch.cat([per_joint, full, shape], dim=1)\n",
        "        return torch.cat([per_joint, shape, full], dim=1)\n",
        MODELS + (_MOD + "discriminator.py",),
        "discriminator: the shape score where the full-pose score belongs",
    ),
    Mutant(
        "disc_rotmats_column_major", _MOD + "discriminator.py",
        "        embed = self.joint_embed(rotmats.reshape(rotmats.shape[0], self.num_joints, 9))\n",
        "        embed = self.joint_embed(rotmats.transpose(-1, -2)"
        ".reshape(rotmats.shape[0], self.num_joints, 9))\n",
        MODELS + (_MOD + "discriminator.py",),
        "discriminator flattens each rotation column-major (scores R^T)",
    ),
    # ---- models/keypoint_regressor.py --------------------------------------------
    Mutant(
        "kpreg_confidence_dropped", _MOD + "keypoint_regressor.py",
        "        features = self.embed(torch.cat([weighted, c], -1).flatten(1))\n",
        "        features = self.embed(torch.cat([weighted, torch.ones_like(c)], -1).flatten(1))\n",
        MODELS + (_MOD + "keypoint_regressor.py",),
        "KeypointRegressor: the confidence column replaced by ones",
    ),
    Mutant(
        "kpreg_missing_not_selected", _MOD + "keypoint_regressor.py",
        "        weighted = torch.where(c > 0, keypoints * c, 0.0)\n",
        "        weighted = keypoints * c\n",
        MODELS + (_MOD + "keypoint_regressor.py",),
        "KeypointRegressor multiplies by the confidence: a NaN missing keypoint leaks",
    ),
    # ---- models/outputs.py -------------------------------------------------------
    Mutant(
        "outputs_spin_layout_paper", _MOD + "outputs.py",
        '                   camera="pred_camera", camera_convention="spin")\n',
        '                   camera="pred_camera", camera_convention="paper")\n',
        MODELS + (_MOD + "outputs.py",),
        "OutputLayout.spin reads SPIN's camera in the paper's convention",
    ),
    Mutant(
        "outputs_spin_divides", _MOD + "outputs.py",
        "        camera = torch.cat([camera[:, :1], camera[:, :1] * camera[:, 1:]], dim=1)\n",
        "        camera = torch.cat([camera[:, :1], camera[:, 1:] / camera[:, :1]], dim=1)\n",
        MODELS + (_MOD + "outputs.py",),
        "read_regressor_output: SPIN camera t = t' / s instead of s t'",
    ),
    Mutant(
        "outputs_4dh_layout_paper", _MOD + "outputs.py",
        '                   betas="pred_smpl_params.betas", camera="pred_cam",\n'
        '                   camera_convention="spin")\n',
        '                   betas="pred_smpl_params.betas", camera="pred_cam",\n'
        '                   camera_convention="paper")\n',
        MODELS + (_MOD + "outputs.py",),
        "OutputLayout.four_d_humans reads 4D-Humans' camera in the paper's convention",
    ),
    Mutant(
        "outputs_root_last", _MOD + "outputs.py",
        "        pose = torch.cat([root, pose], dim=1)\n",
        "        pose = torch.cat([pose, root], dim=1)\n",
        MODELS + (_MOD + "outputs.py",),
        "read_regressor_output puts a separate global_orient after the body pose",
    ),
    # ---- models/backbone.py ------------------------------------------------------
    Mutant(
        "backbone_one_stage_short", _MOD + "backbone.py",
        "        for stage in range(depth):\n",
        "        for stage in range(depth - 1):\n",
        MODELS + (_MOD + "backbone.py",),
        "SmallConvBackbone builds depth - 1 stride-2 stages",
    ),
    # ---- render/rasterize.py -----------------------------------------------------
    Mutant(
        "rast_zbuffer_farthest", _REN + "rasterize.py",
        "    key = floats[0] + floats[1] * (pair + ints[0]).to(dtype)\n",
        "    key = -(floats[0] + floats[1] * (pair + ints[0]).to(dtype))\n",
        RENDER, "z-buffer keeps the farthest face (the comparison flipped)",
    ),
    Mutant(
        "rast_half_pixel_offset", _REN + "rasterize.py",
        "    x, y = x - col0, y - row0\n",
        "    x, y = x - col0 - 0.5, y - row0 - 0.5\n",
        RENDER, "coverage tested at (x + 0.5, y + 0.5) instead of the pixel centres",
    ),
    Mutant(
        "rast_bary_permuted", _REN + "rasterize.py",
        "    bary.index_copy_(0, covered, (weights / weights.sum(1, keepdim=True)).to("
        "bary.dtype))\n",
        "    bary.index_copy_(0, covered, (weights.roll(1, 1) / weights.sum(1, keepdim=True))"
        ".to(bary.dtype))\n",
        RENDER, "barycentric weights written in the wrong corner order",
    ),
    Mutant(
        "rast_cull_flipped", _REN + "rasterize.py",
        "        valid &= area < 0\n",
        "        valid &= area > 0\n",
        RENDER, "cull_backfaces keeps the back faces",
    ),
    Mutant(
        "rast_no_perspective_correction", _REN + "rasterize.py",
        "        weights = weights * coef[_IZ:].t()\n",
        "        weights = weights\n",
        RENDER, "perspective rasterization returns screen-space barycentrics",
    ),
    Mutant(
        "rast_float64_winner_amax", _REN + "rasterize.py",
        '            best.scatter_reduce_(0, pixel[nearest], rows[nearest], "amin")\n',
        '            best.scatter_reduce_(0, pixel[nearest], rows[nearest], "amax")\n',
        RENDER, "float64 z-buffer picks the face with amax against the int64-max "
        "sentinel: no float64 pixel is ever covered",
    ),
    Mutant(
        "rast_last_column_dropped", _REN + "rasterize.py",
        "    col1 = _max3(x).floor_().clamp_(-1, width - 1)\n",
        "    col1 = _max3(x).floor_().clamp_(-1, width - 2)\n",
        RENDER, "the last image column is never covered (box clamp off by one)",
    ),
    # ---- render/renderer.py ------------------------------------------------------
    Mutant(
        "render_uv_v_not_flipped", _REN + "renderer.py",
        "        grid = torch.stack([2 * pixel_uv[..., 0] - 1, 1 - 2 * pixel_uv[..., 1]], -1)\n",
        "        grid = torch.stack([2 * pixel_uv[..., 0] - 1, 2 * pixel_uv[..., 1] - 1], -1)\n",
        RENDER, "texture sampled with v down (row 0 at v = 0)",
    ),
    Mutant(
        "render_parts_farthest_corner", _REN + "renderer.py",
        "        nearest = frags.bary.argmax(-1, keepdim=True)  # (B, H, W, 1)\n",
        "        nearest = frags.bary.argmin(-1, keepdim=True)  # (B, H, W, 1)\n",
        RENDER, "part labels from the corner with the smallest barycentric",
    ),
    Mutant(
        "render_normals_flipped", _REN + "renderer.py",
        "    face_normals = torch.linalg.cross(tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] -"
        " tri[:, :, 0])\n",
        "    face_normals = torch.linalg.cross(tri[:, :, 2] - tri[:, :, 0], tri[:, :, 1] -"
        " tri[:, :, 0])\n",
        RENDER, "shading normals point inwards",
    ),
    Mutant(
        "render_smooth_normals_unweighted", _REN + "renderer.py",
        "            1, faces.reshape(-1), face_normals.repeat_interleave(3, dim=1)\n",
        "            1, faces.reshape(-1), F.normalize(face_normals, dim=-1).repeat_interleave("
        "3, dim=1)\n",
        RENDER, "smooth shading: vertex normals not area-weighted",
    ),
    Mutant(
        "render_depth_background_inf", _REN + "renderer.py",
        "    depth = torch.where(covered, frags.zbuf[:, None], 0.0)\n",
        "    depth = frags.zbuf[:, None]\n",
        RENDER, "render_mesh's depth is +inf on the background instead of 0",
    ),
    # ---- losses/composite.py (the texture range) ---------------------------------
    Mutant(
        "composite_texture_range_unchecked", _L + "composite.py",
        '        if "texture" in running and not self._texture_range_checked:\n',
        "        if False:\n",
        LOSSES, "TexturePoseLoss takes maps of 0-255 images without a word",
    ),
    # ---- metrics/state.py --------------------------------------------------------
    Mutant(
        "metric_state_of_other_settings_loaded", _M + "state.py",
        "        if key is not None and own is not None and not (\n",
        "        if False and not (\n",
        METRICS, "a persistent metric state loads into a metric of other settings",
    ),
    # ---- metrics/segmentation.py -------------------------------------------------
    Mutant(
        "seg_confusion_transposed", _SEG,
        "    codes = target * num_classes + pred  # int64: no wrap-around\n",
        "    codes = pred * num_classes + target  # int64: no wrap-around\n",
        SEGMENTATION, "confusion matrix transposed: false positives and negatives swapped",
    ),
    Mutant(
        "seg_ignored_counted_as_background", _SEG,
        "        codes = torch.where(valid, codes, cells)\n",
        "        codes = torch.where(valid, codes, 0)\n",
        SEGMENTATION, "ignored pixels counted as correct background in the per-class counts",
    ),
    Mutant(
        "seg_label_range_off_by_one", _SEG,
        "    if low < 0 or (num_classes is not None and high >= num_classes):\n",
        "    if low < 0 or (num_classes is not None and high > num_classes):\n",
        SEGMENTATION, "a label equal to num_classes passes the range check",
    ),
    Mutant(
        "seg_ignored_in_total", _SEG,
        "    total = valid.sum().to(torch.int64)\n",
        "    total = torch.tensor(target.numel(), dtype=torch.int64, device=target.device)\n",
        SEGMENTATION, "ignored pixels counted in the accuracy's denominator",
    ),
    Mutant(
        "seg_f1_without_background", _SEG,
        "        f1 = per_class[present].mean()\n",
        "        f1 = per_class[1:][present[1:]].mean()\n",
        SEGMENTATION, "mean F1 leaves out the background class",
    ),
    Mutant(
        "seg_ignored_background_inverted", _SEG,
        "            correct = correct + (pred[ignored] == 0).sum().to(torch.int64)\n",
        "            correct = correct + (pred[ignored] != 0).sum().to(torch.int64)\n",
        SEGMENTATION, "ignored_as_background: ignored pixels correct where predicted foreground",
    ),
    Mutant(
        "seg_metric_fn_from_fp", _SEG,
        "        self.fn += counts.fn\n",
        "        self.fn += counts.fp\n",
        SEGMENTATION, "SegmentationMetric accumulates the false positives as false negatives",
    ),
    Mutant(
        "seg_foreground_threshold", _SEG,
        "    target_fg = (target > 0).to(torch.int64)\n",
        "    target_fg = (target > 1).to(torch.int64)\n",
        SEGMENTATION, "foreground scores: target label 1 counted as background",
    ),
    # ---- training/data/spin_data.py ----------------------------------------------
    Mutant(
        "spin_confidence_dropped", _DAT + "spin_data.py",
        "        keypoints = _to_smpl(np.concatenate([normalised, part[:, 2:]], 1))\n",
        "        keypoints = _to_smpl(np.concatenate([normalised, np.ones_like(part[:, 2:])],"
        " 1))\n",
        SPIN, "SPIN's keypoint confidence column replaced by ones (missing keypoints used)",
    ),
    Mutant(
        "spin_scale_100", _DAT + "spin_data.py",
        '        side = 200.0 * float(self.data["scale"][index])\n',
        '        side = 100.0 * float(self.data["scale"][index])\n',
        SPIN, "SPIN box side 100 * scale instead of 200 * scale",
    ),
    Mutant(
        "spin_has_smpl_ignored", _DAT + "spin_data.py",
        '        fitted = "has_smpl" not in self.data or self.data["has_smpl"][index] > 0\n',
        "        fitted = True\n",
        SPIN, "SPIN's has_smpl ignored: placeholder zero poses used as labels",
    ),
    Mutant(
        "spin_centre_swapped", _DAT + "spin_data.py",
        '        cx, cy = self.data["center"][index]\n',
        '        cy, cx = self.data["center"][index]\n',
        SPIN, "SPIN crop centre read as (y, x)",
    ),
    Mutant(
        "spin_legs_left_right", _DAT + "spin_data.py",
        "SPIN_J24_TO_SMPL = (8, 5, 2, 1, 4, 7, 21, 19, 17, 16, 18, 20, 12, -1, 0,\n",
        "SPIN_J24_TO_SMPL = (7, 4, 1, 2, 5, 8, 21, 19, 17, 16, 18, 20, 12, -1, 0,\n",
        SPIN, "SPIN's right and left legs mapped to the other side's SMPL joints",
    ),
    Mutant(
        "spin_crop_half_pixel", _DAT + "spin_data.py",
        "        affine = np.array([[k, 0.0, (size - 1) / 2 - k * cx],\n",
        "        affine = np.array([[k, 0.0, size / 2 - k * cx],\n",
        SPIN, "SPIN crop: box centre half a pixel off in x (pixel-centre convention)",
    ),
    Mutant(
        "spin_normalise_corners", _DAT + "spin_data.py",
        "        normalised = (2 * pixels + 1) / size - 1  # OpenCV pixels, align_corners=False\n",
        "        normalised = 2 * pixels / size - 1  # OpenCV pixels, align_corners=False\n",
        SPIN, "SPIN keypoints normalised without the half-pixel offset",
    ),
    Mutant(
        "spin_bgr_image", _DAT + "spin_data.py",
        "        image = torch.from_numpy(crop[..., ::-1].copy()).permute(2, 0, 1).float() / 255\n",
        "        image = torch.from_numpy(crop.copy()).permute(2, 0, 1).float() / 255\n",
        SPIN, "SPIN crops in OpenCV's BGR order, not RGB",
    ),
    Mutant(
        "spin_pelvis_spin_index", _DAT + "spin_data.py",
        "                if joints[0, 3] > 0:  # the losses and metrics centre on the pelvis\n",
        "                if joints[14, 3] > 0:  # the losses and metrics centre on the pelvis\n",
        SPIN, "3D joints kept by SPIN's pelvis index applied to SMPL's order",
    ),
    Mutant(
        "spin_box_side_in_pixels_accepted", _DAT + "spin_data.py",
        "            if side[i] > _MAX_SIDE_PER_IMAGE * longer:\n",
        "            if False:\n",
        SPIN, "a SPIN scale given in pixels (a 40000 px box: black crops) is accepted",
    ),
    # ---- training/data/spin_groups.py ---------------------------------------------
    Mutant(
        "spin_groups_h36m_without_camera", _DAT + "spin_groups.py",
        '_H36M = re.compile(r"(?P<clip>S\\d+_.+\\.\\d+)_(?P<frame>\\d+)\\.\\w+")\n',
        '_H36M = re.compile(r"(?P<clip>S\\d+_.+)\\.\\d+_(?P<frame>\\d+)\\.\\w+")\n',
        SPIN_GROUPS, "Human3.6M clips merge the four cameras of an action",
    ),
    Mutant(
        "spin_groups_frames_in_file_order", _DAT + "spin_groups.py",
        "    return keys, _ranks(keys, numbers), \"; \".join(parts)\n",
        "    return keys, _ranks(keys, range(len(names))), \"; \".join(parts)\n",
        SPIN_GROUPS, "clip frames in the file's (glob) order, not by their numbers",
    ),
    Mutant(
        "spin_groups_folder_allows_two_people", _DAT + "spin_groups.py",
        "    if not callable(groups) and groups != \"image\":\n",
        "    if False:\n",
        SPIN_GROUPS, "a folder listing an image twice (two people) is one clip",
    ),
    Mutant(
        "spin_groups_files_share_clips", _DAT + "spin_groups.py",
        '    return ImageGroups([f"{namespace}:{c}" for c in clips], frames, rule)\n',
        '    return ImageGroups([f"{c}" for c in clips], frames, rule)\n',
        SPIN_GROUPS, "the clips of two SPIN files of one layout share their groups",
    ),
    Mutant(
        "sampler_short_groups_dropped", _R + "data/sampler.py",
        "                if self.keep_short_groups:\n",
        "                if False:\n",
        ("tests/training/test_spin_groups.py", *SAMPLER),
        "keep_short_groups drops the short groups anyway",
    ),
    # ---- training/data/dataset.py ------------------------------------------------
    Mutant(
        "collate_confidence_unmasked", _DAT + "dataset.py",
        '        out["keypoint_confidence"] = conf * has_kp[:, None].to(conf.dtype)\n',
        '        out["keypoint_confidence"] = conf\n',
        DATASET, "collate does not zero the confidence of samples without keypoints",
        equivalent=True,
        reason="PoseSample requires keypoint_confidence exactly when keypoints are given, and "
               "_stack_optional fills the samples lacking it with zeros, so conf is already 0 "
               "where has_kp is False",
    ),
    Mutant(
        "collate_pose_fill_zeros", _DAT + "dataset.py",
        "    fill = torch.eye(ref.shape[-1], dtype=ref.dtype).expand_as(ref) if name in (\n",
        "    fill = torch.zeros_like(ref) if name in (\n",
        DATASET, "collate fills missing poses and extrinsics with zeros, not the identity",
    ),
    Mutant(
        "collate_has_label_all_true", _DAT + "dataset.py",
        "    return torch.stack(rows), torch.tensor(present)\n",
        "    return torch.stack(rows), torch.ones(len(present), dtype=torch.bool)\n",
        DATASET, "collate marks every sample as carrying every stacked label",
    ),
    # ---- training/data/folder.py -------------------------------------------------
    Mutant(
        "folder_size_swapped", _DAT + "folder.py",
        "        shifted = e.keypoints[:, :2] + np.array([left, top], dtype=np.float64)\n",
        "        shifted = e.keypoints[:, :2] + np.array([top, left], dtype=np.float64)\n",
        FOLDER, "load_folder pads a non-square image but moves the keypoints by (top, left)",
    ),
    Mutant(
        "folder_write_bgr", _DAT + "folder.py",
        "        cv2.imwrite(str(root / name), rgb[..., ::-1])\n",
        "        cv2.imwrite(str(root / name), rgb)\n",
        FOLDER, "write_folder writes RGB where OpenCV expects BGR (channels swapped)",
    ),
    Mutant(
        "folder_reflection_accepted", _DAT + "folder.py",
        "    if error > _ROTATION_TOLERANCE or determinant < 0:\n",
        "    if error > _ROTATION_TOLERANCE:\n",
        FOLDER, "load_folder takes a reflection as a view's extrinsics",
    ),
    Mutant(
        "folder_normalised_keypoints_accepted", _DAT + "units.py",
        "    if np.abs(xy).max() > NORMALISED_BOUND:\n",
        "    if True:\n",
        (*FOLDER, "tests/training/test_spin_data.py"),
        "the readers take normalised keypoints as pixels (all in the corner pixel)",
    ),
    Mutant(
        "train_instants_cut", _DAT + "datamodule.py",
        "whole = [*instants, *given]",
        "whole = [*given]",
        ("tests/training/test_datamodule.py", "tests/training/test_train_command.py",
         *TRAINING),
        "train cuts a data folder's multi-view instants into windows of 5 views",
    ),
    Mutant(
        "train_folder_extrinsics_dropped", _DAT + "datamodule.py",
        '            kw["extrinsics"] = data.extrinsics[i]\n',
        "            pass\n",
        ("tests/training/test_datamodule.py", "tests/training/test_train_command.py",
         *TRAINING),
        "train drops a data folder's extrinsics (mesh consistency without calibration)",
    ),
    Mutant(
        "train_views_in_file_order", _DAT + "datamodule.py",
        "frame=view if view >= 0 else int(data.frame[i]),",
        "frame=int(data.frame[i]),",
        ("tests/training/test_datamodule.py", "tests/training/test_train_command.py",
         *TRAINING),
        "an instant's views in the file's order, not by camera",
    ),
    Mutant(
        "train_resume_other_data", _R + "commands/train.py",
        '    if given is not None and recorded["data_fingerprint"] not in (None, given):\n',
        "    if False:\n",
        ("tests/training/test_train_resume_checks.py", *TRAINING),
        "train --resume goes on over another data folder of the same options",
    ),
    Mutant(
        "fit_command_views_fitted_monocular", _R + "commands/fit.py",
        "    multiview = data.multiview()\n",
        "    multiview = False\n",
        ("tests/training/test_fit_command.py", *TRAINING),
        "kornia-tpose fit fits multi-view instants without mesh consistency",
    ),
    Mutant(
        "fit_command_extrinsics_dropped", _R + "commands/fit.py",
        "extrinsics=extrinsics, progress=lambda step, terms: bar.update(1))",
        "progress=lambda step, terms: bar.update(1))",
        ("tests/training/test_fit_command.py", *TRAINING),
        "kornia-tpose fit ignores a data folder's extrinsics",
    ),
    Mutant(
        "train_smpl_fits_with_any_body", _R + "commands/train.py",
        '    if args.smpl_weight <= 0 or not {"pose", "shape"} <= set(train.data):\n',
        "    if True:\n",
        ("tests/training/test_train_command.py", *TRAINING),
        "train --smpl-weight starts with a body of other parameters (fails at step 1)",
    ),
    Mutant(
        "demo_folder_views_fitted_monocular", _R + "commands/demo.py",
        "        if folder.multiview():  # the views of instants: the multi-view rows (Table 5)\n",
        "        if False:\n",
        ("tests/training/test_demo_command.py", *TRAINING),
        "demo --data fits a folder of multi-view instants with the monocular rows",
    ),
    Mutant(
        "demo_folder_extrinsics_dropped", _R + "commands/demo.py",
        "real=real, target_joints=joints, extrinsics=extrinsics,",
        "real=real, target_joints=joints,",
        ("tests/training/test_demo_command.py", *TRAINING),
        "demo --data ignores a data folder's extrinsics",
    ),
    Mutant(
        "sampler_whole_groups_cut", _R + "data/sampler.py",
        "            if k is None or whole:\n",
        "            if k is None:\n",
        SAMPLER, "GroupBatchSampler cuts the whole_groups into windows too",
    ),
    # ---- training/data/image_files.py --------------------------------------------
    Mutant(
        "png_header_width_height", _DAT + "image_files.py",
        '    width, height, bits, colour = _unpack(">IIBB", raw, 16)\n',
        '    height, width, bits, colour = _unpack(">IIBB", raw, 16)\n',
        IMAGE_FILES, "PNG header read as height, width",
    ),
    Mutant(
        "decoded_bytes_grey", _DAT + "image_files.py",
        "        return self.width * self.height * max(self.channels, 3) * max(1, -(-self.bits"
        " // 8))\n",
        "        return self.width * self.height * self.channels * max(1, -(-self.bits // 8))\n",
        IMAGE_FILES, "decoded size of a grey image counted at one channel (decoded as three)",
    ),
    Mutant(
        "bmp_top_down_height", _DAT + "image_files.py",
        '    return ImageHeader("bmp", abs(width), abs(height), 4 if bpp == 32 else 3, 8)\n',
        '    return ImageHeader("bmp", abs(width), height, 4 if bpp == 32 else 3, 8)\n',
        IMAGE_FILES, "a top-down BMP (negative height) refused",
    ),
    # ---- training/synthetic/motion.py --------------------------------------------
    Mutant(
        "motion_flip_after_yaw", _SYN + "motion.py",
        "    root = flip @ axis_angle_to_rotmat(body_pose[:, 0])\n",
        "    root = axis_angle_to_rotmat(body_pose[:, 0]) @ flip\n",
        SYNTHETIC, "global orientation R_y(yaw) R_x(pi) instead of R_x(pi) R_y(yaw)",
    ),
    Mutant(
        "motion_root_clamped", _SYN + "motion.py",
        "    low[0], high[0] = -math.inf, math.inf  # the root turns freely (its yaw only)\n",
        "    low[0], high[0] = -_DEFAULT_LIMIT, _DEFAULT_LIMIT\n",
        SYNTHETIC, "the root's yaw clamped to +-0.15 rad (people never turn away)",
    ),
    Mutant(
        "motion_root_clamped_at_the_back", _SYN + "motion.py",
        "    low[0], high[0] = -math.inf, math.inf  # the root turns freely (its yaw only)\n",
        "    low[0], high[0] = -math.pi, math.pi\n",
        ("tests/training/test_motion.py", *SYNTHETIC),
        "the root's yaw clamped to [-pi, pi]: clips freeze at the back view",
    ),
    # ---- training/synthetic/benchmark.py -----------------------------------------
    Mutant(
        "synthetic_groups_collide", _SYN + "benchmark.py",
        '            return clip_id * c.views + self.view\n',
        '            return clip_id + self.view\n',
        SYNTHETIC, "clip groups of different views and clips share ids",
    ),
    Mutant(
        "synthetic_translation_unscaled", _SYN + "benchmark.py",
        "                trans = -scale[:, None] * centre + jitter\n",
        "                trans = -centre + jitter\n",
        SYNTHETIC, "synthetic cameras centre the pelvis without the scale",
    ),
    # ---- found by this session's walkthrough and property tests -----------------------
    Mutant(
        "metrics_update_key_without_settings", _M + "mpjpe.py",
        "        self._add_update_key(self.alignment, self.root, self.joints)\n",
        "        self._add_update_key()\n",
        ("tests/metrics/test_collection_and_precision.py", *METRICS),
        "MPJPE and PA-MPJPE share a MetricCollection compute group after an empty batch",
    ),
    Mutant(
        "metrics_state_cast_by_to_dtype", _M + "state.py",
        "    return value.to(device=moved.device)\n",
        "    return moved\n",
        ("tests/metrics/test_collection_and_precision.py", *METRICS),
        "metric.to(float16) / Lightning's 16-true casts the float64 sums",
    ),
    Mutant(
        "metrics_centroid_plain_mean", _M + "procrustes.py",
        "    return first + (points - first).mean(dim=-2, keepdim=True)\n",
        "    return points.mean(dim=-2, keepdim=True)\n",
        ("tests/properties/test_metrics_procrustes.py", *METRICS),
        "a collapsed prediction's centroid rounding leaves a spread: s != 0, N-MPJPE fits it",
    ),
    Mutant(
        "mapper_forward_blames_faces", _T + "mapper.py",
        "                                          precision, own_faces=True,\n",
        "                                          precision, own_faces=False,\n",
        TEXTURE, "a mapper given another mesh's vertices blames the faces",
    ),
    Mutant(
        "folder_group_name_refused", _DAT + "folder.py",
        "    if not isinstance(group, str):\n",
        "    if True:\n",
        FOLDER, "a data folder refuses a clip name as its group",
    ),
    Mutant(
        "checkpoint_reader_takes_any_pickle", _R + "lightning/checkpoint.py",
        "    _check_is_module_checkpoint(saved, path, name, needs_config, expected)\n",
        "    pass\n",
        ("tests/training/test_checkpoint_unreadable.py", *TRAINING),
        "a readable pickle that is no checkpoint is loaded on (a misleading error later)",
    ),
    Mutant(
        "skinning_weight_sums_made_per_call", _K + "skinning.py",
        "        weight_sums = lbs_weights.sum(-1) if cache is None else "
        "cache.weight_sums(lbs_weights)\n",
        "        weight_sums = lbs_weights.sum(-1)\n",
        KERNELS, "the body's weight sums and offset basis remade on every forward",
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
