"""TexturePoseLoss and the fields of LossInputs: terms given in part, the total when no
term runs, and errors that name the fields the user set (not the term functions'
arguments)."""

import re

import pytest
import torch
from torch import nn

from kornia_tpose.geometry import axis_angle_to_rotmat
from kornia_tpose.geometry.camera import WeakPerspectiveCamera
from kornia_tpose.losses import (
    TERM_NAMES,
    LossInputs,
    SilhouetteTarget,
    TexturePoseLoss,
    camera_scale_loss,
    joints3d_loss,
    keypoint_loss,
)

B = 2


def _camera(dtype=torch.float32, device="cpu"):
    return WeakPerspectiveCamera.from_vector(
        torch.tensor([[0.9, 0.0, 0.0]] * B, dtype=dtype, device=device))


def _fields(**overrides):
    """Every field of a small batch (float32, CPU), the overrides replacing some."""
    g = torch.Generator().manual_seed(0)

    def r(*s):
        return torch.randn(*s, generator=g)

    masks = torch.zeros(B, 1, 8, 8)
    masks[:, :, 2:6, 2:6] = 1.0
    values = dict(
        group=torch.tensor([0, 0]),
        texture=torch.rand(B, 3, 6, 6, generator=g),
        visibility=torch.ones(B, 1, 6, 6),
        betas=r(B, 10),
        mesh_vertices=r(B, 7, 3),
        joints=r(B, 24, 3),
        camera=_camera(),
        camera_scale=torch.full((B,), 0.9),
        keypoints=r(B, 24, 2) * 0.5,
        keypoint_confidence=torch.ones(B, 24),
        fake_scores=r(B, 25),
        pred_rotmats=axis_angle_to_rotmat(r(B, 24, 3)),
        gt_rotmats=axis_angle_to_rotmat(r(B, 24, 3)),
        gt_betas=r(B, 10),
        pred_joints3d=r(B, 24, 3),
        gt_joints3d=r(B, 24, 3),
        pred_vertices=r(B, 7, 3),
        gt_vertices=r(B, 7, 3),
        projected_vertices=r(B, 9, 2) * 0.5,
        silhouette=SilhouetteTarget.from_masks(masks),
    )
    values.update(overrides)
    return values


def _only(names, **overrides):
    """A LossInputs with only the fields ``names`` of :func:`_fields` set."""
    values = _fields(**overrides)
    return LossInputs(**{name: values[name] for name in names})


ALL = {name: 1.0 for name in TERM_NAMES}


# --- no term runs -------------------------------------------------------------------


def test_total_of_no_term_backpropagates_to_nothing():
    # the reproducer: the tutorial's loss.total.backward() raised "element 0 of tensors
    # does not require grad" from torch.autograd when no term applied
    model = nn.Linear(2, 2)
    loss = TexturePoseLoss({"keypoints": 1.0, "texture": 1.0})
    out = loss(LossInputs(betas=model(torch.ones(B, 2)).repeat(1, 5)))  # nothing asks
    assert out.terms == {} and out.weights == {}
    assert out.total.shape == () and float(out.total.detach()) == 0.0
    assert out.total.requires_grad
    out.total.backward()  # a no-op: no parameter receives a gradient
    assert all(p.grad is None for p in model.parameters())
    assert out.to_dict() == {"loss": 0.0}


def test_total_of_no_term_follows_the_inputs_and_grad_mode():
    loss = TexturePoseLoss({"texture": 1.0})
    double = loss(LossInputs(betas=torch.zeros(B, 10, dtype=torch.float64)))
    assert double.total.dtype == torch.float64 and double.terms == {}
    assert loss(LossInputs()).total.dtype == torch.get_default_dtype()
    with torch.no_grad():
        assert not loss(LossInputs()).total.requires_grad


# --- terms given in part ------------------------------------------------------------

PARTIAL = [
    # (term, fields set, fields missing), each in the order of the term's inputs
    ("keypoints", ("keypoints", "keypoint_confidence", "camera"), ("joints",)),
    ("keypoints", ("joints", "keypoint_confidence", "camera"), ("keypoints",)),
    ("texture", ("texture", "visibility"), ("group",)),
    ("texture", ("texture", "group"), ("visibility",)),
    ("shape", ("group",), ("betas",)),
    ("mesh", ("group",), ("mesh_vertices",)),
    ("smpl", ("pred_rotmats", "gt_rotmats", "betas"), ("gt_betas",)),
    ("smpl", ("gt_rotmats", "betas", "gt_betas"), ("pred_rotmats",)),
    ("joints3d", ("gt_joints3d",), ("pred_joints3d",)),
    ("vertices", ("gt_vertices",), ("pred_vertices",)),
    ("silhouette", ("silhouette",), ("projected_vertices",)),
]


@pytest.mark.parametrize("term, given, missing", PARTIAL)
def test_a_term_given_in_part_is_an_error_naming_it(term, given, missing):
    # the reproducer: keypoints without joints (or texture maps without group) made
    # the term vanish silently from the loss
    loss = TexturePoseLoss({term: 2.0})
    message = (f"the {term!r} term (weight 2.0) needs {', '.join(TERM_NAMES[term])}; "
               f"got {', '.join(given)} but not {', '.join(missing)}")
    with pytest.raises(ValueError, match=r"^LossInputs: " + re.escape(message)):
        loss(_only(given))
    # the same fields for a term switched off, or every field of the term: no error
    assert TexturePoseLoss({term: 0.0, "adversarial": 1.0})(_only(given)).terms == {}
    complete = TexturePoseLoss({term: 2.0})(_only(given + missing))
    assert set(complete.terms) == {term}


def test_every_term_given_in_part_is_listed():
    loss = TexturePoseLoss({"keypoints": 1.0, "texture": 1.0, "shape": 0.1})
    # the audit's batch: keypoints, texture maps and group, but neither joints nor betas
    with pytest.raises(ValueError) as info:
        loss(_only(("keypoints", "keypoint_confidence", "texture", "visibility", "group")))
    message = str(info.value)
    assert "'keypoints' term (weight 1.0)" in message and "but not joints" in message
    assert "or leave keypoints, keypoint_confidence at None to skip the term" in message
    assert "'shape' term (weight 0.1)" in message and "but not betas" in message
    assert "'texture'" not in message  # complete, it would run


def test_predictions_alone_ask_for_no_term():
    # what a batch without labels leaves out: its labels, not the predictions
    preds = ("joints", "camera", "pred_joints3d", "pred_rotmats", "betas", "pred_vertices",
             "projected_vertices", "mesh_vertices")
    loss = TexturePoseLoss({n: 1.0 for n in ("keypoints", "joints3d", "smpl", "vertices",
                                             "silhouette", "texture")})
    inputs = _only(preds)
    inputs.joints3d_mask = torch.zeros(B, dtype=torch.bool)  # masks ask for nothing
    inputs.smpl_mask = inputs.vertices_mask = inputs.joints3d_mask
    assert loss(inputs).terms == {}


# --- errors name the fields ---------------------------------------------------------

NAMED = [
    # (weights, fields set, overrides, error, message)
    ({"keypoints": 1.0}, ("joints", "keypoints", "keypoint_confidence", "camera"),
     {"keypoints": _fields()["keypoints"].double()}, TypeError,
     r"keypoints: expected dtype torch.float32 (that of joints, keypoint_confidence, "
     r"camera), got torch.float64"),
    ({"keypoints": 1.0}, ("joints", "keypoints", "keypoint_confidence", "camera"),
     {"camera": _camera(torch.float64)}, TypeError,
     r"camera: expected dtype torch.float32 (that of joints, keypoints, "
     r"keypoint_confidence), got torch.float64"),
    ({"keypoints": 1.0}, ("joints", "keypoints", "keypoint_confidence", "camera"),
     {"keypoints": _fields()["keypoints"].to("meta")}, ValueError,
     r"keypoints: expected a tensor on cpu (the device of joints, camera, "
     r"keypoint_confidence), got one on meta"),
    ({"keypoints": 1.0}, ("joints", "keypoints", "keypoint_confidence", "camera"),
     {"camera": _camera(device="meta")}, ValueError,
     r"camera: expected parameters on cpu (the device of joints, keypoints, "
     r"keypoint_confidence), got them on meta"),
    ({"keypoints": 1.0}, ("joints", "keypoints", "keypoint_confidence", "camera"),
     {"keypoint_confidence": torch.ones(B, 24, 1)}, ValueError,
     r"keypoint_confidence: expected shape (B=2, K=24), got (2, 24, 1)"),
    ({"keypoints": 1.0}, ("joints", "keypoints", "keypoint_confidence", "camera"),
     {"joints": torch.zeros(B, 24, 2)}, ValueError,
     r"joints (3D joints, with a camera): expected shape (B=2, K=24, 3), got (2, 24, 2)"),
    ({"keypoints": 1.0}, ("joints", "keypoints", "keypoint_confidence", "camera"),
     {"joints": torch.full((B, 24, 3), float("nan"))}, ValueError,
     r"joints: expected finite values where the confidence is > 0"),
    ({"camera_scale": 1.0}, ("camera_scale",), {"camera_scale": torch.ones(B, 1)},
     ValueError, r"camera_scale: expected shape (B), got (2, 1)"),
    ({"joints3d": 1.0}, ("pred_joints3d", "gt_joints3d"),
     {"gt_joints3d": torch.zeros(B, 17, 4)}, ValueError,
     r"gt_joints3d: expected shape (B=2, J=24, 4), got (2, 17, 4)"),
    ({"joints3d": 1.0}, ("pred_joints3d", "gt_joints3d", "joints3d_confidence"),
     {"gt_joints3d": torch.zeros(B, 24, 4), "joints3d_confidence": torch.ones(B, 24)},
     ValueError, r"joints3d_confidence: gt_joints3d of shape (B, J, 4) already hold the "
     r"confidence in their last column; pass joints3d_confidence=None or gt_joints3d of "
     r"shape (B, J, 3)"),
    ({"joints3d": 1.0}, ("pred_joints3d", "gt_joints3d", "joints3d_confidence"),
     {"joints3d_confidence": torch.ones(B, 24, dtype=torch.float64)}, TypeError,
     r"joints3d_confidence: expected dtype torch.float32 (that of pred_joints3d, "
     r"gt_joints3d), got torch.float64"),
    ({"joints3d": 1.0}, ("pred_joints3d", "gt_joints3d", "joints3d_mask"),
     {"joints3d_mask": torch.ones(3, dtype=torch.bool)}, ValueError,
     r"joints3d_mask: expected shape (B=2), got (3,)"),
    ({"smpl": 1.0}, ("pred_rotmats", "gt_rotmats", "betas", "gt_betas"),
     {"betas": torch.zeros(B, 10, dtype=torch.float64)}, TypeError,
     r"betas: expected dtype torch.float32 (that of pred_rotmats, gt_rotmats, gt_betas), "
     r"got torch.float64"),
    ({"smpl": 1.0}, ("pred_rotmats", "gt_rotmats", "betas", "gt_betas", "smpl_mask"),
     {"smpl_mask": torch.ones(B, 1, dtype=torch.bool)}, ValueError,
     r"smpl_mask: expected shape (B=2), got (2, 1)"),
    ({"vertices": 1.0}, ("pred_vertices", "gt_vertices", "vertices_mask"),
     {"vertices_mask": torch.tensor([0.5, 1.0])}, ValueError,
     r"vertices_mask: expected bool or 0/1 values"),
    ({"mesh": 1.0}, ("mesh_vertices", "group"), {"mesh_vertices": torch.zeros(B, 7, 2)},
     ValueError, r"mesh_vertices: expected shape (B, N, 3), got (2, 7, 2)"),
    ({"mesh": 1.0}, ("mesh_vertices", "group", "extrinsics_rotation"),
     {"extrinsics_rotation": torch.eye(3, dtype=torch.float64).expand(B, 3, 3)}, TypeError,
     r"extrinsics_rotation: expected dtype torch.float32 (that of mesh_vertices), "
     r"got torch.float64"),
    ({"silhouette": 1.0}, ("projected_vertices", "silhouette"),
     {"projected_vertices": torch.zeros(B, 9, 3)}, ValueError,
     r"projected_vertices: expected shape (B, N, 2), got (2, 9, 3)"),
    ({"silhouette": 1.0}, ("projected_vertices", "silhouette"),
     {"silhouette": torch.ones(B, 8, 8)}, TypeError,
     r"silhouette: expected a SilhouetteTarget, got Tensor"),
    ({"silhouette": 1.0}, ("projected_vertices", "silhouette"),
     {"projected_vertices": torch.zeros(3, 9, 2)}, ValueError,
     r"silhouette.mask: expected shape (B=3, H, W), got (2, 8, 8)"),
    ({"texture": 1.0, "shape": 1.0}, ("group", "texture", "visibility", "betas"),
     {"betas": torch.zeros(B, 10, device="meta")}, ValueError,
     r"betas: expected a tensor on cpu (the device of group), got one on meta"),
]


@pytest.mark.parametrize("weights, given, overrides, error, message", NAMED)
def test_errors_through_the_composite_name_the_fields(weights, given, overrides, error,
                                                      message):
    # the reproducer: the messages said points, scale, gt_joints, confidence (the term
    # functions' arguments), blamed confidence for float64 keypoints and named "the
    # device of scale" for a camera on another device
    inputs = _only(given, **overrides)
    with pytest.raises(error, match="^" + re.escape(message)):
        TexturePoseLoss(weights)(inputs)


def test_joints_not_one_per_keypoint_point_to_keypoint_joints():
    # the reproducer: 14 LSP keypoints against the 24 joints of the body said
    # "points (3D joints, with a camera): expected shape (B=2, K=14, 3), got (2, 24, 3)"
    values = _fields()
    inputs = _only(("joints", "keypoints", "keypoint_confidence", "camera"),
                   keypoints=values["keypoints"][:, :14],
                   keypoint_confidence=values["keypoint_confidence"][:, :14])
    with pytest.raises(ValueError, match=r"^joints: expected one joint per keypoint") as info:
        TexturePoseLoss({"keypoints": 1.0})(inputs)
    assert "got 24" in str(info.value) and "(14, as keypoints (2, 14, 2) holds)" in str(
        info.value)
    assert "TexturePoseConfig.keypoint_joints" in str(info.value)
    inputs.joints = values["joints"][:, list(range(10, 24))]  # one per keypoint: it runs
    assert set(TexturePoseLoss({"keypoints": 1.0})(inputs).terms) == {"keypoints"}


def test_the_term_functions_keep_their_argument_names():
    kp, conf = torch.zeros(B, 24, 2), torch.ones(B, 24)
    with pytest.raises(TypeError, match=r"^points: expected dtype torch.float32"):
        keypoint_loss(kp.double(), kp, conf)
    with pytest.raises(ValueError, match=r"^scale: expected shape \(B\), got \(2, 1\)"):
        camera_scale_loss(torch.ones(B, 1))
    with pytest.raises(ValueError, match=r"^gt_joints: expected shape \(B=2, J=24, 4\)"):
        joints3d_loss(torch.zeros(B, 24, 3), torch.zeros(B, 17, 4))


def test_each_term_passes_its_fields_to_the_parameters_it_names():
    # The table that feeds each term names the default module's parameters: renaming or
    # reordering one fails here (instead of passing a field to the wrong parameter, or
    # leaving errors named after the old argument).
    import dataclasses
    import inspect

    from kornia_tpose.losses.composite import _TERMS

    fields = {f.name for f in dataclasses.fields(LossInputs)}
    for name, term in _TERMS.items():
        parameters = list(inspect.signature(term.default().forward).parameters)
        assert [parameter for parameter, _ in term.arguments] == parameters, name
        passed = [field for _, field in term.arguments]
        assert set(passed) <= fields and set(term.required + term.optional) == set(passed), name


def test_keypoint_loss_blames_the_keypoints_or_camera_that_differ():
    # the reproducer: float64 keypoints (or keypoints on another device) between float32
    # points and confidence were reported as a wrong confidence, a camera on another
    # device as points not on "the device of scale"
    points, kp, conf = torch.zeros(B, 24, 3), torch.zeros(B, 24, 2), torch.ones(B, 24)
    with pytest.raises(TypeError, match=re.escape(
            "keypoints: expected dtype torch.float32 (that of points and confidence), got "
            "torch.float64")):
        keypoint_loss(points[..., :2], kp.double(), conf)
    with pytest.raises(ValueError, match=re.escape(
            "keypoints: expected a tensor on cpu (the device of points and confidence), got "
            "one on meta")):
        keypoint_loss(points[..., :2], kp.to("meta"), conf)
    with pytest.raises(ValueError, match=re.escape(
            "camera: expected parameters on cpu (the device of points and keypoints), got "
            "them on meta")):
        keypoint_loss(points, kp, conf, camera=_camera(device="meta"))
    # the other mismatches keep their messages
    with pytest.raises(TypeError, match=r"^confidence: expected dtype torch.float32"):
        keypoint_loss(points[..., :2], kp, conf.double())
