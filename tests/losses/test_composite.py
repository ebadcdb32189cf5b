import math
from types import MappingProxyType

import numpy as np
import pytest
import torch
from torch import nn

from kornia_tpose.geometry import axis_angle_to_rotmat
from kornia_tpose.geometry.camera import WeakPerspectiveCamera
from kornia_tpose.losses import (
    TERM_NAMES,
    LossInputs,
    LossWeights,
    SilhouetteTarget,
    TextureConsistencyLoss,
    TexturePoseLoss,
    joints3d_loss,
    keypoint_loss,
    lsgan_generator_loss,
    mesh_consistency_loss,
    shape_consistency_loss,
    silhouette_loss_naive,
    smpl_parameter_loss,
    texture_consistency_loss,
    vertex_loss,
)


def _full_inputs(dtype=torch.float64):
    g = torch.Generator().manual_seed(0)

    def r(*s):
        return torch.randn(*s, generator=g, dtype=dtype)

    return LossInputs(
        group=torch.tensor([0, 0, 1, 1]),
        texture=r(4, 3, 6, 6),
        visibility=(r(4, 1, 6, 6) > 0).to(dtype),
        betas=r(4, 10),
        mesh_vertices=r(4, 7, 3),
        joints=r(4, 5, 3),
        camera=WeakPerspectiveCamera.from_vector(r(4, 3).abs() + 0.1),
        keypoints=r(4, 5, 2),
        keypoint_confidence=r(4, 5).abs(),
        fake_scores=r(4, 25),
        pred_rotmats=r(4, 24, 3, 3),
        gt_rotmats=axis_angle_to_rotmat(r(4, 24, 3)),  # labels are rotations
        gt_betas=r(4, 10),
        smpl_mask=torch.tensor([True, False, True, False]),
        pred_joints3d=r(4, 14, 3),
        gt_joints3d=r(4, 14, 3),
        pred_vertices=r(4, 7, 3),
        gt_vertices=r(4, 7, 3),
        vertices_mask=torch.tensor([False, True, True, True]),
        camera_scale=r(4) * 0.1,
        projected_vertices=r(4, 9, 2) * 0.7,
        silhouette=SilhouetteTarget.from_masks(_MASKS),
    )


_MASKS = torch.zeros(4, 1, 8, 8)
_MASKS[:, :, 2:6, 1:5] = 1.0
_MASKS[1, :, 5:8, 4:8] = 1.0


def test_every_term_equals_its_function_and_total_is_weighted_sum():
    x = _full_inputs()
    weights = dict(zip(TERM_NAMES, [1.0, 0.1, 2.0, 3.0, 0.01, 1.5, 5.0, 0.5, 0.2, 0.7, 0.3],
                       strict=True))
    out = TexturePoseLoss(weights)(x)
    expected = {
        "texture": texture_consistency_loss(x.texture, x.visibility, x.group),
        "shape": shape_consistency_loss(x.betas, x.group),
        "mesh": mesh_consistency_loss(x.mesh_vertices, x.group),
        "keypoints": keypoint_loss(x.joints, x.keypoints, x.keypoint_confidence, camera=x.camera),
        "adversarial": lsgan_generator_loss(x.fake_scores),
        "smpl": smpl_parameter_loss(x.pred_rotmats, x.gt_rotmats, x.betas, x.gt_betas,
                                    x.smpl_mask),
        "joints3d": joints3d_loss(x.pred_joints3d, x.gt_joints3d),
        "vertices": vertex_loss(x.pred_vertices, x.gt_vertices, x.vertices_mask),
        # the shape prior by its definition, sum_k beta_k^2 averaged over the batch
        "betas_norm": sum(float(b) ** 2 for b in x.betas.flatten()) / x.betas.shape[0],
        # SPIN's camera term by its definition, mean of exp(-10 s)^2
        "camera_scale": sum(math.exp(-10 * float(s)) ** 2 for s in x.camera_scale) / 4,
        "silhouette": silhouette_loss_naive(x.projected_vertices, _MASKS),
    }
    assert set(out.terms) == set(expected)
    for name, value in expected.items():
        torch.testing.assert_close(out.terms[name], torch.as_tensor(value, dtype=out.total.dtype))
    total = sum(weights[k] * v for k, v in expected.items())
    torch.testing.assert_close(out.total, total)
    logs = out.to_dict()
    assert set(logs) == {"loss", *(f"loss/{k}" for k in expected)}


def test_loss_weights_is_the_same_as_a_dict_of_its_names():
    x = _full_inputs()
    weights = LossWeights(keypoints=2.0, texture=1.0, shape=0.1, joints3d=5.0, betas_norm=0.3)
    from_type = TexturePoseLoss(weights)(x)
    from_dict = TexturePoseLoss({"keypoints": 2.0, "texture": 1.0, "shape": 0.1,
                                 "joints3d": 5.0, "betas_norm": 0.3})(x)
    assert set(from_type.terms) == {"keypoints", "texture", "shape", "joints3d", "betas_norm"}
    torch.testing.assert_close(from_type.total, from_dict.total)
    assert from_type.weights == from_dict.weights
    assert set(LossWeights().as_dict()) == set(TERM_NAMES)


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf"), "1", True])
def test_loss_weights_refuse_bad_values(bad):
    with pytest.raises((ValueError, TypeError), match="LossWeights.texture"):
        LossWeights(texture=bad)
    with pytest.raises(TypeError, match="weights: expected a LossWeights or a mapping"):
        TexturePoseLoss([("texture", 1.0)])


BAD_WEIGHTS = [
    (-1.0, ValueError, r"expected a finite weight >= 0, got -1.0"),
    (float("nan"), ValueError, r"expected a finite weight >= 0, got nan"),
    (float("inf"), ValueError, r"expected a finite weight >= 0, got inf"),
    (-float("inf"), ValueError, r"expected a finite weight >= 0, got -inf"),
    (np.float32("nan"), ValueError, r"expected a finite weight >= 0, got nan"),
    ("1", TypeError, r"expected a number, got str"),
    (True, TypeError, r"expected a number, got bool"),
    (None, TypeError, r"expected a number, got NoneType"),
    (torch.tensor(1.0), TypeError, r"expected a number, got Tensor"),
    ([1.0], TypeError, r"expected a number, got list"),
]


@pytest.mark.parametrize("bad, error, message", BAD_WEIGHTS)
def test_weights_given_as_a_mapping_get_the_loss_weights_checks(bad, error, message):
    # the reproducer: {"texture": nan} or -1 was taken as it came (a NaN or negative loss)
    with pytest.raises(error, match=r"^LossWeights.texture: " + message):
        LossWeights(texture=bad)
    for mapping in ({"texture": bad}, MappingProxyType({"keypoints": 1.0, "texture": bad})):
        with pytest.raises(error, match=r"^weights\['texture'\]: " + message):
            TexturePoseLoss(mapping)
        with pytest.raises(error, match=r"^weights\['texture'\]: " + message):
            LossWeights.from_mapping(mapping)


@pytest.mark.parametrize("bad, error, message", BAD_WEIGHTS)
def test_weights_set_after_construction_get_the_same_checks(bad, error, message):
    # `weights.texture = -3.0` was accepted (the constructor alone checked)
    weights = LossWeights(texture=1.0)
    with pytest.raises(error, match=r"^LossWeights.texture: " + message):
        weights.texture = bad
    assert weights.texture == 1.0
    weights.texture = np.float32(0.5)  # a number is stored as a Python float
    assert weights.texture == 0.5 and type(weights.texture) is float


def test_a_misspelt_weight_is_refused_not_kept():
    # `weights.textures = 1.0` made an attribute that no loss reads
    weights = LossWeights()
    with pytest.raises(AttributeError, match=r"^LossWeights.textures: no such term; the terms "
                       r"are keypoints, texture, shape"):
        weights.textures = 1.0
    assert weights == LossWeights()


def test_weights_mapping_names_and_numbers():
    with pytest.raises(ValueError, match=r"^weights: unknown loss terms \['textur'\]"):
        TexturePoseLoss({"textur": 1.0, "texture": float("nan")})  # names are checked first
    with pytest.raises(ValueError, match=r"^weights: unknown loss terms \[0, 'x'\]"):
        TexturePoseLoss({0: 1.0, "x": 1.0})
    with pytest.raises(TypeError, match=r"^cfg: expected a mapping"):
        LossWeights.from_mapping([("texture", 1.0)], "cfg")
    # numpy numbers are numbers; names left out of a mapping have weight 0
    weights = LossWeights.from_mapping({"texture": np.float32(0.5), "shape": np.int64(2)})
    assert weights.as_dict() == {**dict.fromkeys(TERM_NAMES, 0.0), "texture": 0.5, "shape": 2.0}
    assert type(weights.texture) is float and LossWeights(mesh=np.float64(3)).mesh == 3.0
    loss = TexturePoseLoss(MappingProxyType({"texture": 1, "shape": 0}))
    assert loss.weights == weights.as_dict() | {"texture": 1.0, "shape": 0.0}
    assert set(loss.terms) == {"texture"}


def test_modules_must_be_modules():
    with pytest.raises(TypeError, match=r"^modules\['texture'\]: expected a torch.nn.Module, "
                       r"got function"):
        TexturePoseLoss({"texture": 1.0}, modules={"texture": texture_consistency_loss})
    with pytest.raises(TypeError, match=r"^modules: expected None or a mapping"):
        TexturePoseLoss({"texture": 1.0}, modules=[TextureConsistencyLoss()])


def test_absent_inputs_and_zero_weights_are_skipped():
    x = _full_inputs()
    x.gt_joints3d = None
    out = TexturePoseLoss({"texture": 1.0, "joints3d": 1.0, "shape": 0.0})(x)
    assert set(out.terms) == {"texture"}
    torch.testing.assert_close(out.total, out.terms["texture"])
    empty = TexturePoseLoss({"texture": 1.0})(LossInputs())
    assert float(empty.total) == 0.0 and empty.terms == {}


def test_custom_module_and_unknown_names():
    x = _full_inputs()
    custom = TextureConsistencyLoss(penalty="charbonnier", photometric=True)
    out = TexturePoseLoss({"texture": 2.0}, modules={"texture": custom})(x)
    torch.testing.assert_close(
        out.terms["texture"],
        texture_consistency_loss(x.texture, x.visibility, x.group, penalty="charbonnier",
                                 photometric=True),
    )
    with pytest.raises(ValueError, match="weights.*textur"):
        TexturePoseLoss({"textur": 1.0})
    with pytest.raises(ValueError, match="modules"):
        TexturePoseLoss({"texture": 1.0}, modules={"prior": nn.Identity()})
    with pytest.raises(TypeError, match="inputs"):
        TexturePoseLoss({"texture": 1.0})({"texture": x.texture})


def test_backward_through_the_total():
    x = _full_inputs()
    x.texture.requires_grad_()
    x.betas.requires_grad_()
    out = TexturePoseLoss({"texture": 1.0, "shape": 1.0, "smpl": 1.0})(x)
    out.total.backward()
    assert x.texture.grad is not None and bool(torch.isfinite(x.betas.grad).all())


def test_optional_inputs_reach_their_terms():
    """texel_weight and the extrinsics change the terms exactly as in the functions."""
    from dataclasses import replace

    from kornia_tpose.geometry.rotations import axis_angle_to_rotmat

    x = _full_inputs()
    g = torch.Generator().manual_seed(1)
    weight = torch.rand(4, 1, 6, 6, generator=g, dtype=torch.float64)
    weight[:, :, :3] = 0.0
    rotation = axis_angle_to_rotmat(torch.randn(4, 3, generator=g, dtype=torch.float64))
    translation = torch.randn(4, 3, generator=g, dtype=torch.float64)
    y = replace(x, texel_weight=weight, extrinsics_rotation=rotation,
                extrinsics_translation=translation)
    loss = TexturePoseLoss({"texture": 1.0, "mesh": 1.0})
    with_options, without = loss(y).terms, loss(x).terms
    torch.testing.assert_close(
        with_options["texture"],
        texture_consistency_loss(x.texture, x.visibility, x.group, texel_weight=weight))
    torch.testing.assert_close(
        with_options["mesh"],
        mesh_consistency_loss(x.mesh_vertices, x.group, rotation=rotation,
                              translation=translation))
    for name in ("texture", "mesh"):
        assert abs(float(with_options[name]) - float(without[name])) > 1e-3, name


@pytest.mark.parametrize(("scale", "shift", "hint"), [
    (255.0, 0.0, "images of 0-255 values are divided by 255"),
    (4.0, -2.0, "images normalised by a mean and a standard deviation are mapped before it"),
])
def test_texture_maps_that_are_not_colours_warn_once(scale, shift, hint):
    """Maps of 0-255 images made the texture term ~250 times larger, outweighing every
    other term, without a word (the training data are checked; LossInputs were not)."""
    import warnings

    from kornia_tpose.core.check import value_checks

    g = torch.Generator().manual_seed(0)
    colours = LossInputs(texture=torch.rand(4, 3, 6, 6, generator=g),
                         visibility=torch.ones(4, 1, 6, 6), group=torch.tensor([0, 0, 1, 1]))
    loss = TexturePoseLoss(LossWeights(texture=1.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        loss(colours)  # colours in [0, 1]: no warning, and none is checked again
    other = LossInputs(texture=colours.texture * scale + shift,
                       visibility=colours.visibility, group=colours.group)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        loss(other)  # the check ran on the first batch
    fresh = TexturePoseLoss(LossWeights(texture=1.0))
    with value_checks(False), warnings.catch_warnings():
        warnings.simplefilter("error")
        fresh(other)  # value checks off: not checked (yet)
    with pytest.warns(UserWarning, match=r"LossInputs.texture: expected colours in \[0, 1\] "
                      r"\(the texture weight is set for them\), got values in \[") as caught:
        value = fresh(other).total
    assert hint in str(caught[0].message)
    assert caught[0].filename == __file__  # the caller's line, not torch's module code
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fresh(other)  # once per loss
    # the value is the term of the maps as given: warned, not changed
    torch.testing.assert_close(value, texture_consistency_loss(
        other.texture, other.visibility, other.group))
