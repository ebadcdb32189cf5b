"""The compact reprs: output dataclasses print tensor shapes, modules their settings."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
import torch

from kornia_tpose.body.synthetic import synthetic_smpl, synthetic_uv
from kornia_tpose.core.display import dataclass_repr, describe, settings_repr
from kornia_tpose.geometry import WeakPerspectiveCamera
from kornia_tpose.losses import (
    CameraScaleLoss,
    Joints3dLoss,
    KeypointLoss,
    LSGANGeneratorLoss,
    MeshConsistencyLoss,
    ShapeConsistencyLoss,
    SilhouetteLoss,
    SMPLParameterLoss,
    TextureConsistencyLoss,
    VertexLoss,
)
from kornia_tpose.losses.composite import LossInputs, TexturePoseLoss
from kornia_tpose.losses.silhouette import SilhouetteTarget
from kornia_tpose.metrics import MPJPE, NMPJPE, PAMPJPE
from kornia_tpose.metrics.mpjpe import JointError
from kornia_tpose.metrics.procrustes import procrustes_align
from kornia_tpose.metrics.segmentation import (
    SegmentationAccuracy,
    SegmentationMetric,
    segmentation_scores,
)
from kornia_tpose.render.renderer import Lighting, MeshRenderer
from kornia_tpose.texture import TextureMapper, UVAtlas
from kornia_tpose.texture.obj import UVLayout


def _tensor_text(shape: tuple[int, ...], dtype: str = "float32") -> str:
    """The expected description of a tensor, written out independently of the helper."""
    return f"Tensor(shape={shape}, dtype={dtype}, device=cpu)"


@dataclasses.dataclass
class Inner:
    a: torch.Tensor
    __repr__ = dataclass_repr


@dataclasses.dataclass
class Outer:
    inner: Inner
    maybe: torch.Tensor | None
    extra: torch.Tensor | None = None
    items: tuple = ()
    __repr__ = dataclass_repr


@pytest.fixture(scope="module")
def body():
    return synthetic_smpl()


@pytest.fixture(scope="module")
def posed(body):
    gen = torch.Generator().manual_seed(0)
    pose = 0.2 * torch.randn(2, 72, generator=gen)
    return body(betas=torch.zeros(2, 10), body_pose=pose[:, 3:], global_orient=pose[:, :3])


def test_body_output_repr_is_short_and_names_every_field_with_its_shape(body, posed):
    text = repr(posed)
    assert len(text.splitlines()) < 20 and len(text) < 1200
    n, j = body.num_vertices, posed.joints.shape[1]
    expected = {
        "vertices": (2, n, 3), "joints": (2, j, 3), "canonical_vertices": (2, n, 3),
        "canonical_joints": (2, j, 3), "rotmats": (2, 24, 3, 3), "betas": (2, 10),
    }
    assert [f.name for f in dataclasses.fields(posed)] == list(expected)
    for name, shape in expected.items():
        assert f"{name}={_tensor_text(shape)}" in text
    assert text.startswith("BodyOutput(") and "tensor(" not in text


def test_body_output_behaviour_is_unchanged(posed):
    # eq stays the dataclass's (field by field; tensors make it ambiguous), fields as before
    assert type(posed).__eq__ is not object.__eq__
    assert "__eq__" in vars(type(posed)) and dataclasses.replace(posed) == posed
    assert Lighting() == Lighting() and Lighting(ambient=0.1) != Lighting()


def test_requires_grad_shown_only_when_set_and_scalars_by_value():
    x = torch.zeros(3, 2, dtype=torch.float64, requires_grad=True)
    assert describe(x) == "Tensor(shape=(3, 2), dtype=float64, device=cpu, requires_grad=True)"
    assert describe(x.detach()) == _tensor_text((3, 2), "float64")
    assert describe(torch.tensor(7)) == "Tensor(7, dtype=int64, device=cpu)"
    assert describe(torch.tensor(0.5)) == "Tensor(0.5, dtype=float32, device=cpu)"
    assert describe(torch.empty(2, 5, device="meta")) == (
        "Tensor(shape=(2, 5), dtype=float32, device=meta)")
    assert describe(torch.empty((), device="meta")) == (
        "Tensor(shape=(), dtype=float32, device=meta)")


def test_dataclass_repr_nests_and_leaves_out_default_none():
    short = Outer(Inner(torch.zeros(1)), None)
    assert repr(short.inner) == "Inner(a=Tensor(shape=(1,), dtype=float32, device=cpu))"
    assert repr(short).splitlines() == [
        "Outer(",
        "    inner=Inner(a=Tensor(shape=(1,), dtype=float32, device=cpu)),",
        "    maybe=None,",  # None, but not a default: shown
        "    items=(),",  # extra, at its default None, is left out
        ")",
    ]
    long = Outer(Inner(torch.zeros(2, 3)), torch.zeros(4), torch.ones(5),
                 (torch.zeros(6), 1))
    assert repr(long).splitlines() == [
        "Outer(",
        "    inner=Inner(a=Tensor(shape=(2, 3), dtype=float32, device=cpu)),",
        "    maybe=Tensor(shape=(4,), dtype=float32, device=cpu),",
        "    extra=Tensor(shape=(5,), dtype=float32, device=cpu),",
        "    items=(Tensor(shape=(6,), dtype=float32, device=cpu), 1),",
        ")",
    ]


def test_long_sequences_are_cut():
    text = describe(list(range(100)))
    assert "... (100 items)" in text and "99" not in text


def test_render_fragments_atlas_and_maps_reprs_are_short(body, posed):
    uv, uv_faces = synthetic_uv()
    atlas = UVAtlas.from_arrays(uv, uv_faces, 16, faces=body.faces, cache=False)
    camera = WeakPerspectiveCamera(torch.full((2,), 0.9), torch.zeros(2, 2))
    mapper = TextureMapper(body.faces, atlas)
    maps = mapper(torch.rand(2, 3, 24, 24), posed.vertices, camera)
    rendered = MeshRenderer((24, 24))(posed.vertices, body.faces, camera,
                                      vertex_colors=torch.ones(2, body.num_vertices, 3))
    num_faces = body.faces.shape[0]
    cases = [
        (atlas, {"face_index": _tensor_text((16, 16), "int64"),
                 "bary": _tensor_text((16, 16, 3), "float64"),
                 "valid": _tensor_text((16, 16), "bool"), "resolution": "16",
                 "num_faces": str(num_faces), "faces": _tensor_text((num_faces, 3), "int64")}),
        (maps, {"texture": _tensor_text((2, 3, 16, 16)),
                "visibility": _tensor_text((2, 1, 16, 16))}),
        (rendered, {"image": _tensor_text((2, 3, 24, 24)), "mask": _tensor_text((2, 1, 24, 24)),
                    "depth": _tensor_text((2, 1, 24, 24)), "part_labels": "None",
                    "pix_to_face": _tensor_text((2, 24, 24), "int64"),
                    "bary": _tensor_text((2, 24, 24, 3)),
                    "zbuf": _tensor_text((2, 24, 24)), "num_faces": str(num_faces)}),
        (rendered.fragments, {"pix_to_face": _tensor_text((2, 24, 24), "int64")}),
    ]
    for value, fields in cases:
        text = repr(value)
        assert len(text.splitlines()) < 20, type(value).__name__
        for name, shown in fields.items():
            assert f"{name}={shown}" in text, (type(value).__name__, name)


def test_metric_and_loss_outputs_reprs_are_short():
    gen = torch.Generator().manual_seed(1)
    source, target = torch.randn(2, 14, 3, generator=gen), torch.randn(2, 14, 3, generator=gen)
    result = procrustes_align(source, target)
    assert repr(result) == (
        "ProcrustesResult(\n"
        f"    aligned={_tensor_text((2, 14, 3))},\n"
        f"    scale={_tensor_text((2,))},\n"
        f"    rotation={_tensor_text((2, 3, 3))},\n"
        f"    translation={_tensor_text((2, 3))},\n"
        ")")
    labels = torch.randint(0, 3, (1, 8, 8), generator=gen)
    scores = segmentation_scores(labels, labels, 3)
    text = repr(scores)
    assert len(text.splitlines()) < 6 and "per_class_f1=" + _tensor_text((3,), "float64") in text
    assert re.search(r"accuracy=Tensor\(1, dtype=float64, device=cpu\)", text)

    loss = TexturePoseLoss({"texture": 1.0, "shape": 0.5})
    inputs = LossInputs(group=torch.tensor([0, 0]), texture=torch.rand(2, 3, 8, 8),
                        visibility=torch.ones(2, 1, 8, 8), betas=torch.zeros(2, 10))
    out = loss(inputs)
    text = repr(out)
    assert len(text.splitlines()) < 10
    assert f"'texture': Tensor({float(out.terms['texture']):.6g}, dtype=float32" in text
    assert "weights={'texture': 1.0, 'shape': 0.5}" in text
    text = repr(inputs)
    assert "betas=" + _tensor_text((2, 10)) in text and "camera=" not in text
    assert len(text.splitlines()) < 10

    target = SilhouetteTarget.from_masks(torch.ones(2, 1, 6, 6))
    assert "mask=" + _tensor_text((2, 6, 6), "bool") in repr(target)


def test_uv_layout_repr_shows_array_shapes():
    uv, uv_faces = synthetic_uv()
    layout = UVLayout(uv, uv_faces, uv_faces.copy(), np.zeros((5, 3)))
    text = repr(layout)
    assert f"uv=ndarray(shape={uv.shape}, dtype=float64)" in text
    assert "vertices=ndarray(shape=(5, 3), dtype=float64)" in text
    assert len(text.splitlines()) < 10


@pytest.mark.parametrize(
    ("module", "shown"),
    [
        (TextureConsistencyLoss(pairs="consecutive", penalty="charbonnier", eps=0.01,
                                photometric=True, photometric_eps=0.002, reduction="none"),
         ["pairs='consecutive'", "penalty='charbonnier'", "eps=0.01", "photometric=True",
          "photometric_eps=0.002", "reduction='none'"]),
        (KeypointLoss(penalty="l1", eps=0.02, reduction="none"),
         ["penalty='l1'", "eps=0.02", "reduction='none'"]),
        (SilhouetteLoss(penalty="l1", eps=0.5, margin=1.5, reduction="none"),
         ["penalty='l1'", "eps=0.5", "margin=1.5", "reduction='none'"]),
        (Joints3dLoss(root=(2, 3), penalty="l2", eps=0.25, reduction="none"),
         ["root=(2, 3)", "penalty='l2'", "eps=0.25", "reduction='none'"]),
        (CameraScaleLoss(sharpness=3.0), ["sharpness=3.0"]),
        (LSGANGeneratorLoss(reduction="none"), ["reduction='none'"]),
        (MeshConsistencyLoss(center=True, pairs="consecutive", penalty="l2", eps=0.5,
                             reduction="none"),
         ["center=True", "pairs='consecutive'", "penalty='l2'", "eps=0.5", "reduction='none'"]),
        (ShapeConsistencyLoss(pairs="consecutive", penalty="l1", eps=0.5),
         ["pairs='consecutive'", "penalty='l1'", "eps=0.5"]),
        (SMPLParameterLoss(betas_weight=0.25, penalty="l1", eps=0.5),
         ["betas_weight=0.25", "penalty='l1'", "eps=0.5"]),
        (VertexLoss(penalty="l2", eps=0.5), ["penalty='l2'", "eps=0.5"]),
        (TexturePoseLoss({"texture": 2.0, "camera_scale": 0.5}),
         ["weights={'texture': 2.0, 'camera_scale': 0.5}"]),
        (PAMPJPE(root=0), ["PAMPJPE(root=0, joints=None)"]),
        (MPJPE(root=(1, 2), joints=[0, 1, 5]), ["root=(1, 2)", "joints=[0, 1, 5]"]),
        (NMPJPE(joints=[3]), ["joints=[3]"]),
        (JointError("scale", root=4), ["alignment='scale'", "root=4"]),
        (SegmentationMetric(num_classes=3, ignore_index=255, ignored_as_background=True),
         ["num_classes=3", "ignore_index=255", "ignored_as_background=True"]),
        (SegmentationAccuracy(foreground=True, count_ignored_as_correct=True),
         ["foreground=True", "count_ignored_as_correct=True"]),
        (MeshRenderer((12, 34), Lighting(ambient=0.2, diffuse=0.8, flat=True)),
         ["image_size=(12, 34)", "lighting=Lighting(ambient=0.2, diffuse=0.8", "flat=True"]),
    ],
    ids=lambda v: type(v).__name__ if isinstance(v, torch.nn.Module) else "",
)
def test_module_repr_names_its_settings(module, shown):
    text = repr(module)
    for item in shown:
        assert item in text, (text, item)


def test_metric_repr_does_not_show_fixed_alignment():
    assert "alignment" not in repr(PAMPJPE()) and "num_classes" not in repr(
        SegmentationAccuracy(foreground=True))


def test_texture_mapper_repr_names_resolution_and_tolerances(body):
    uv, uv_faces = synthetic_uv()
    atlas = UVAtlas.from_arrays(uv, uv_faces, 8, faces=body.faces, cache=False)
    mapper = TextureMapper(body.faces, atlas, depth_tolerance=0.05, min_cos_angle=0.25, erode=2)
    text = repr(mapper)
    texels = int(atlas.valid.sum())
    assert text == (
        f"TextureMapper(resolution=8, faces=({body.faces.shape[0]}, 3), texels={texels}, "
        "depth_tolerance=0.05, min_cos_angle=0.25, erode=2)")


def test_settings_repr():
    assert settings_repr(a=1, b="x", c=None, d=torch.zeros(2)) == (
        "a=1, b='x', c=None, d=Tensor(shape=(2,), dtype=float32, device=cpu)")
