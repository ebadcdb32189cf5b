"""Bad input to the training package gets a clear error naming the argument (or the
config field), what was expected and what came, at the earliest point; valid input
behaves as before."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch import nn

from kornia_tpose.core.check import ShapeError
from kornia_tpose.geometry.camera import WeakPerspectiveCamera
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat, rotmat_to_rot6d
from kornia_tpose.losses.composite import LossWeights
from kornia_tpose.metrics.mpjpe import mpjpe
from kornia_tpose.models import OutputLayout
from kornia_tpose.training.data.dataset import (
    PoseSample,
    SampleListDataset,
    collate_samples,
)
from kornia_tpose.training.fitting.depth_ambiguity import (
    flip_bone_depth,
    texture_reprojection_error,
)
from kornia_tpose.training.fitting.fit import FitConfig, initial_parameters
from kornia_tpose.training.lightning.config import TexturePoseConfig
from kornia_tpose.training.prior.real_poses import RealPoseSampler
from kornia_tpose.training.synthetic.motion import generate_clip, random_poses

# --- 1. RealPoseSampler.from_dataset: items of other shapes --------------------------


@pytest.mark.parametrize("key, other", [("pose", {"pose": torch.zeros(69)}),
                                        ("betas", {"betas": torch.zeros(11)})])
def test_from_dataset_names_the_item_and_key_of_another_shape(key, other):
    items = [{"pose": torch.zeros(72), "betas": torch.zeros(10)} for _ in range(3)]
    items[2] = {**items[2], **other}
    with pytest.raises(ShapeError, match=rf"dataset: .*'{key}'.* item 0's shape "
                                         rf"\({72 if key == 'pose' else 10},\).* in item 2"):
        RealPoseSampler.from_dataset(items)


# --- 2. TexturePoseConfig: pairs, joints_root, keypoint_joints, output ----------------


@pytest.mark.parametrize("kwargs, error, field", [
    ({"pairs": "foo"}, ValueError, "pairs"),
    ({"joints_root": "x"}, ValueError, "joints_root"),
    ({"joints_root": []}, ValueError, "joints_root"),
    ({"keypoint_joints": [1.5]}, TypeError, "keypoint_joints"),
    ({"keypoint_joints": [0, True]}, TypeError, "keypoint_joints"),
    ({"keypoint_joints": "012"}, TypeError, "keypoint_joints"),
    ({"keypoint_joints": 3}, TypeError, "keypoint_joints"),
    ({"keypoint_joints": []}, ValueError, "keypoint_joints"),
    ({"output": "nope"}, ValueError, "output"),
])
def test_config_refuses_at_construction_naming_the_field(kwargs, error, field):
    with pytest.raises(error, match=rf"^TexturePoseConfig\.{field}: expected .*got"):
        TexturePoseConfig(**kwargs)


def test_config_keeps_valid_fields_as_given():
    joints = np.arange(3)
    config = TexturePoseConfig(pairs="consecutive", joints_root=(1, 2),
                               keypoint_joints=joints, output="spin")
    assert config.keypoint_joints is joints and config.joints_root == (1, 2)
    assert config.output == OutputLayout.spin()
    assert TexturePoseConfig(joints_root=None, keypoint_joints=(0, 5)).joints_root is None


def test_keypoint_joints_out_of_range_of_the_body_name_the_field(synthetic_body_and_layout):
    from kornia_tpose.training.lightning.module import TexturePoseModule
    from kornia_tpose.training.lightning.protocol import make_regressor

    body, _ = synthetic_body_and_layout
    net, inputs = make_regressor("keypoints", body)
    module = TexturePoseModule(net, body, config=TexturePoseConfig(
        weights={"keypoints": 1.0}, regressor_inputs=inputs,
        keypoint_joints=[30, *range(1, 24)]))
    batch = collate_samples([PoseSample(torch.rand(3, 8, 8), group=0,
                                        keypoints=torch.zeros(24, 2),
                                        keypoint_confidence=torch.ones(24))])
    with pytest.raises(ValueError, match=r"TexturePoseConfig\.keypoint_joints: expected "
                                         r"joint indices in \[0, 23\].*24 joints.*got \[30\]"):
        module.loss(batch)


# --- 3. initial_parameters, random_poses, generate_clip ---------------------------------


@pytest.mark.parametrize("value", [0, -1, 2.0, True])
def test_initial_parameters_refuses_a_yaw_count_below_one(value, synthetic_body_and_layout):
    body, _ = synthetic_body_and_layout
    with pytest.raises(ValueError, match=rf"yaw_hypotheses: expected an integer >= 1, "
                                         rf"got {value!r}"):
        initial_parameters(body, torch.zeros(2, 24, 2), torch.ones(2, 24), list(range(24)),
                           yaw_hypotheses=value)


@pytest.mark.parametrize("value", [0, -3, 2.5])
def test_random_poses_refuses_a_clip_length_below_one(value):
    with pytest.raises(ValueError, match=rf"clip_length: expected an integer >= 1, "
                                         rf"got {value!r}"):
        random_poses(4, torch.Generator().manual_seed(0), clip_length=value)


@pytest.mark.parametrize("value", [2.5, 3.0, True, 0])
def test_generate_clip_refuses_a_non_integer_frame_count(value):
    with pytest.raises(ValueError, match=rf"num_frames: expected an integer >= 1, "
                                         rf"got {value!r}"):
        generate_clip(value, torch.Generator().manual_seed(0))


def test_generate_clip_takes_numpy_integers_as_ints():
    ours = generate_clip(np.int64(3), torch.Generator().manual_seed(0)).pose
    assert torch.equal(ours, generate_clip(3, torch.Generator().manual_seed(0)).pose)


# --- 4. DemoConfig -----------------------------------------------------------------------


@pytest.mark.parametrize("kwargs, error, field", [
    ({"runs": ("d",)}, ValueError, "runs"),
    ({"runs": ()}, ValueError, "runs"),
    ({"runs": "ab"}, TypeError, "runs"),
    ({"seeds": 0}, ValueError, "seeds"),
    ({"seeds": 1.5}, ValueError, "seeds"),
    ({"real_poses": 0}, ValueError, "real_poses"),
    ({"texture_resolution": 0}, ValueError, "texture_resolution"),
    ({"grouping": "frames"}, ValueError, "grouping"),
    ({"person_masks": 1}, TypeError, "person_masks"),
    ({"fit": {"steps": 3}}, TypeError, "fit"),
])
def test_demo_config_refuses_at_construction_naming_the_field(kwargs, error, field):
    from kornia_tpose.training.commands.demo import DemoConfig

    with pytest.raises(error, match=rf"^DemoConfig\.{field}: expected .*got"):
        DemoConfig(**kwargs)


def test_multiview_config_checks_its_seeds():
    from kornia_tpose.training.commands.demo import DemoConfig, multiview_config

    with pytest.raises(ValueError, match=r"DemoConfig\.seeds: expected an integer >= 1, got 0"):
        multiview_config(0)
    assert DemoConfig(seeds=np.int64(2), runs=["b"]).runs == ["b"]


# --- 5. RealPoseSampler: rot6d_layout at construction, sample's batch size ---------------


def test_sampler_refuses_an_unknown_rot6d_layout_at_construction():
    with pytest.raises(ValueError, match=r"rot6d_layout: expected one of \['interleaved', "
                                         r"'columns'\], got 'bad'"):
        RealPoseSampler(torch.zeros(3, 24, 6), pose_type="rot6d", rot6d_layout="bad")


@pytest.mark.parametrize("value", [2.0, True, -1])
def test_sample_refuses_a_batch_size_that_is_no_count(value):
    sampler = RealPoseSampler(torch.zeros(3, 72))
    with pytest.raises(ValueError, match=rf"batch_size: expected an integer >= 0, "
                                         rf"got {value!r}"):
        sampler.sample(value)


def test_sample_takes_numpy_integers():
    sampler = RealPoseSampler(torch.rand(5, 72))
    ours = sampler.sample(np.int64(4), generator=torch.Generator().manual_seed(1))
    theirs = sampler.sample(4, generator=torch.Generator().manual_seed(1))
    assert torch.equal(ours.rotmats, theirs.rotmats)


# --- 6. FitConfig: numpy integers --------------------------------------------------------


def test_fit_config_takes_numpy_integers_as_synthetic_config_does():
    config = FitConfig(steps=np.int64(3), real_batch=np.int32(8))
    assert (config.steps, config.real_batch) == (3, 8)
    assert type(config.steps) is int and type(config.real_batch) is int
    for value in (True, 2.0, -1):
        with pytest.raises(ValueError, match=r"FitConfig\.steps: expected an integer >= 0"):
            FitConfig(steps=value)


# --- 7. SampleListDataset ----------------------------------------------------------------


def test_sample_list_dataset_names_the_index_of_an_item_that_is_no_sample():
    sample = PoseSample(torch.rand(3, 8, 8), group=0)
    with pytest.raises(TypeError, match=r"samples: expected PoseSample items, got int at "
                                        r"index 1"):
        SampleListDataset([sample, 1])


# --- 8. overlay_masks --------------------------------------------------------------------


def test_overlay_masks_needs_one_label_per_mask():
    pytest.importorskip("cv2")
    from kornia_tpose.training.commands.figures import overlay_masks

    image = np.zeros((8, 8, 3), np.uint8)
    masks = [np.ones((8, 8), bool)] * 2
    with pytest.raises(ValueError, match=r"labels: expected one label per mask \(2\), got 1"):
        overlay_masks(image, masks, ["a"])
    with pytest.raises(ValueError, match=r"masks\[1\]: expected the image's"):
        overlay_masks(image, [masks[0], np.ones((4, 8), bool)], ["a", "b"])
    assert overlay_masks(image, masks, ["a", "b"]).shape == (8, 24, 3)


# --- 9. evaluate_module reads the output through config.output --------------------------


class _Truth(nn.Module):
    """The test frames' true parameters, native (RegressorOutput) or in a user's layout."""

    def __init__(self, rotmats, betas, camera, native: bool):
        super().__init__()
        self.rotmats, self.betas, self.camera, self.native = rotmats, betas, camera, native
        self.dummy = nn.Parameter(torch.zeros(()))

    def forward(self, images):
        from kornia_tpose.models.regressor import RegressorOutput

        if self.native:
            return RegressorOutput(rot6d=rotmat_to_rot6d(self.rotmats), rotmats=self.rotmats,
                                   betas=self.betas, camera=self.camera, iterations=[])
        return {"pose6d": rotmat_to_rot6d(self.rotmats, "columns"), "shape": self.betas,
                "cam": self.camera}


@pytest.mark.parametrize("native", [True, False])
def test_evaluate_module_reads_any_declared_output_layout(tiny_benchmark,
                                                          synthetic_body_and_layout, native):
    from kornia_tpose.training.lightning.module import TexturePoseModule
    from kornia_tpose.training.lightning.protocol import evaluate_module

    body, _ = synthetic_body_and_layout
    data = tiny_benchmark
    test = data.indices("test")
    rotmats = axis_angle_to_rotmat(data.pose[test].float())
    layout = OutputLayout() if native else OutputLayout(
        pose="pose6d", rot6d_layout="columns", betas="shape", camera="cam")
    module = TexturePoseModule(
        _Truth(rotmats, data.betas[test].float(), data.camera[test].float(), native), body,
        config=TexturePoseConfig(weights=LossWeights(keypoints=1.0), output=layout))
    scores = evaluate_module(module, body, data, "clip", torch.device("cpu"))
    # the truth's joints are the data's 3D joints: both errors vanish
    assert scores["mpjpe"] < 1e-3 and scores["pa_mpjpe"] < 1e-3
    # and a wrong pose (the frames' rest pose) is scored as the metric scores it
    rest = torch.eye(3).expand_as(rotmats).clone()
    rest[:, 0] = rotmats[:, 0]
    module.regressor.rotmats = rest
    scores = evaluate_module(module, body, data, "clip", torch.device("cpu"))
    joints = body(pose=rest, betas=data.betas[test].float(), pose_type="rotmat").joints
    expected = float(mpjpe(joints, data.joints3d[test].to(joints.dtype), root=0))
    assert scores["mpjpe"] > 1.0 and math.isclose(scores["mpjpe"], expected, rel_tol=1e-4)


# --- 10. flip_bone_depth, texture_reprojection_error ------------------------------------


def test_flip_bone_depth_checks_joints_and_frames():
    parents = [-1, 0, 1]
    rotmats = torch.eye(3).repeat(2, 3, 1, 1)
    joints = torch.rand(2, 3, 3)
    with pytest.raises(ShapeError, match=r"joints: expected .*got \(2, 2, 3\)"):
        flip_bone_depth(rotmats, joints[:, :2], parents, (1, 2))
    with pytest.raises(ShapeError, match=r"joints"):
        flip_bone_depth(rotmats, joints[:1], parents, (1, 2))
    with pytest.raises(TypeError, match=r"frames: expected a bool tensor.*torch\.int64"):
        flip_bone_depth(rotmats, joints, parents, (1, 2), frames=torch.tensor([1, 0]))
    # extra joints after the tree's (a body that appends markers) are fine
    extra = torch.cat([joints, torch.rand(2, 4, 3)], 1)
    assert torch.equal(flip_bone_depth(rotmats, extra, parents, (1, 2)),
                       flip_bone_depth(rotmats, joints, parents, (1, 2)))


def _reprojection_inputs(batch=2, size=8):
    vertices = torch.tensor([[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [0.0, 0.5, 0.0]])
    return dict(
        images=torch.rand(batch, 3, size, size), masks=torch.ones(batch, 1, size, size),
        vertices=vertices.expand(batch, -1, -1).clone(),
        camera=WeakPerspectiveCamera.from_vector(torch.tensor([[1.0, 0.0, 0.0]] * batch)),
        faces=torch.tensor([[0, 1, 2]]), face_uv=torch.rand(1, 3, 2),
        texture_sum=torch.rand(batch, 3, 4, 4), texture_weight=torch.ones(batch, 1, 4, 4))


@pytest.mark.parametrize("change, error, pattern", [
    ({"faces": [[0, 1, 2]]}, TypeError, r"faces: expected a torch\.Tensor, got list"),
    ({"vertices": torch.zeros(2, 3, 2)}, ShapeError, r"vertices"),
    ({"vertices": torch.zeros(1, 3, 3)}, ShapeError, r"vertices"),
    ({"camera": WeakPerspectiveCamera.from_vector(torch.tensor([[1.0, 0.0, 0.0]] * 3))},
     ShapeError, r"camera: expected 2 cameras \(one per frame of images\), got 3"),
    ({"camera": torch.tensor([[1.0, 0.0, 0.0]] * 2)}, TypeError,
     r"camera: expected a WeakPerspectiveCamera, got Tensor"),
])
def test_texture_reprojection_error_checks_faces_vertices_and_cameras(change, error, pattern):
    inputs = _reprojection_inputs()
    assert texture_reprojection_error(**inputs).shape == (2,)
    with pytest.raises(error, match=pattern):
        texture_reprojection_error(**{**inputs, **change})
