"""Per-vertex part labels from the skinning weights."""

from __future__ import annotations

import pytest
import torch

from kornia_tpose.body.parts import PART_NAMES, SMPL_JOINT_TO_PART, part_labels_from_weights
from kornia_tpose.body.smpl import SMPL_JOINT_NAMES
from kornia_tpose.body.synthetic import synthetic_smpl


def test_joint_to_part_table_by_name():
    for name, part in zip(SMPL_JOINT_NAMES, SMPL_JOINT_TO_PART):
        if name in ("neck", "head"):
            assert PART_NAMES[part] == "head"
        elif any(k in name for k in ("shoulder", "elbow", "wrist", "hand")):
            assert PART_NAMES[part] == name.split("_")[0] + "_arm"
        elif any(k in name for k in ("hip", "knee", "ankle", "foot")):
            assert PART_NAMES[part] == name.split("_")[0] + "_leg"
        else:
            assert PART_NAMES[part] == "torso"


def test_convention_part_ids_on_the_synthetic_body():
    model = synthetic_smpl()
    labels = part_labels_from_weights(model.lbs_weights)
    assert labels.dtype == torch.int64 and labels.shape == (model.num_vertices,)
    assert set(labels.tolist()) == {1, 2, 3, 4, 5, 6}  # 0 (background) is never a vertex
    v = model.v_template
    mean = {PART_NAMES[i]: v[labels == i].mean(0) for i in range(1, 7)}
    assert mean["head"][1] > mean["torso"][1] > mean["left_leg"][1]
    assert mean["left_arm"][0] > 0.3 > -0.3 > mean["right_arm"][0]
    assert mean["left_leg"][0] > 0 > mean["right_leg"][0]


def test_bad_weights():
    with pytest.raises(ValueError, match="lbs_weights"):
        part_labels_from_weights(torch.zeros(5, 23))
    with pytest.raises(TypeError, match="lbs_weights"):
        part_labels_from_weights(torch.zeros(5, 24, dtype=torch.int64))
