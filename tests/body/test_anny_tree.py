"""Pure parts of the Anny body that need neither anny nor a converted file."""

import sys

import pytest
import torch

from kornia_tpose.body.anny.convert import (
    ANNY_INSTALL_HINT,
    MEAN_PHENOTYPES,
    betas_to_phenotypes,
    cache_dir,
    find_converted,
    phenotypes_to_betas,
)
from kornia_tpose.body.anny.lbs import align_rotation, tpose_rotations
from kornia_tpose.body.anny.tree import (
    ANNY_JOINT_NAMES,
    ANNY_PARENTS,
    JOINT_BONES,
    TPOSE_SEGMENTS,
    bone_to_joint,
)
from kornia_tpose.body.smpl import SMPL_JOINT_NAMES


def test_tree_is_smpls():
    assert ANNY_JOINT_NAMES == SMPL_JOINT_NAMES
    assert len(ANNY_PARENTS) == len(JOINT_BONES) == 24
    assert ANNY_PARENTS[0] == -1
    assert all(0 <= p < j for j, p in enumerate(ANNY_PARENTS) if j)
    for j, bone in enumerate(JOINT_BONES):  # left joints use .L bones, right ones .R
        side = ANNY_JOINT_NAMES[j].split("_")[0]
        if side in ("left", "right"):
            assert bone.endswith(".L" if side == "left" else ".R"), (j, bone)


def test_bone_to_joint_rules():
    labels = ["root", "spine05", "spine04", "spine03", "metacarpal1.L", "finger1-1.L",
              "finger2-2.L", "toe1-1.R", "eye.L", "upperleg01.L"]
    parents = [-1, 0, 1, 2, 3, 4, 5, 0, 3, 0]
    joints = bone_to_joint(labels, parents)
    names = [ANNY_JOINT_NAMES[j] for j in joints]
    assert names == ["pelvis", "pelvis", "pelvis", "spine1", "spine1", "left_hand",
                     "left_hand", "right_foot", "spine1", "left_hip"]


def test_bone_to_joint_rejects_bad_input():
    with pytest.raises(ValueError, match="bone_parents"):
        bone_to_joint(["root", "spine05"], [-1])
    with pytest.raises(ValueError, match="root"):
        bone_to_joint(["spine05"], [-1])


def test_align_rotation_is_the_smallest_rotation(generator):
    a = torch.randn(64, 3, generator=generator, dtype=torch.float64)
    b = torch.randn(64, 3, generator=generator, dtype=torch.float64)
    r = align_rotation(a, b)
    eye = torch.eye(3, dtype=torch.float64)
    torch.testing.assert_close(r @ r.transpose(-1, -2), eye.expand(64, 3, 3))
    torch.testing.assert_close(torch.linalg.det(r), torch.ones(64, dtype=torch.float64))
    an, bn = a / a.norm(dim=-1, keepdim=True), b / b.norm(dim=-1, keepdim=True)
    torch.testing.assert_close((r @ an[..., None])[..., 0], bn)
    axis = torch.linalg.cross(an, bn, dim=-1)  # the rotation axis is a x b
    torch.testing.assert_close((r @ axis[..., None])[..., 0], axis)
    angle = torch.arccos(((r.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1, 1))
    torch.testing.assert_close(angle, torch.arccos((an * bn).sum(-1)))


def test_convention_tpose_rotations_point_arm_segments_along_x(generator):
    joints = torch.randn(3, 24, 3, generator=generator, dtype=torch.float64)
    for j, towards, sign in TPOSE_SEGMENTS:  # arms roughly sideways, as in any A-pose
        joints[:, towards] = joints[:, j] + torch.tensor([sign * 0.3, -0.2, 0.05])
    t = tpose_rotations(joints)
    for j, towards, sign in TPOSE_SEGMENTS:
        d = (t[:, j] @ (joints[:, towards] - joints[:, j])[..., None])[..., 0]
        d = d / d.norm(dim=-1, keepdim=True)
        torch.testing.assert_close(d, torch.tensor([sign, 0.0, 0.0]).expand(3, 3).double())
    legs_spine_head = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15]
    eye = torch.eye(3, dtype=torch.float64).expand(3, len(legs_spine_head), 3, 3)
    torch.testing.assert_close(t[:, legs_spine_head], eye)
    torch.testing.assert_close(t[:, 22], t[:, 20])
    torch.testing.assert_close(t[:, 23], t[:, 21])


def test_phenotype_betas_roundtrip():
    p = torch.tensor([[0.1, 0.7, 0.9, 0.5, 0.3, 1.0]])
    torch.testing.assert_close(betas_to_phenotypes(phenotypes_to_betas(p)), p)
    assert phenotypes_to_betas(torch.tensor(MEAN_PHENOTYPES)).abs().max() == 0


def test_cache_dir_env_override(monkeypatch, tmp_path):
    monkeypatch.setenv("KORNIA_TPOSE_CACHE", str(tmp_path))
    assert cache_dir() == tmp_path
    monkeypatch.delenv("KORNIA_TPOSE_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "kornia_tpose"


def test_find_converted_without_anny_takes_newest(monkeypatch, tmp_path):
    import kornia_tpose.body.anny.convert as convert

    monkeypatch.setattr(convert, "_installed_anny_version", lambda: None)
    assert find_converted(tmp_path) is None
    (tmp_path / "anny_0.1_f1.npz").write_bytes(b"")
    newer = tmp_path / "anny_0.2_f1.npz"
    newer.write_bytes(b"")
    import os

    os.utime(newer, (2e9, 2e9))
    assert find_converted(tmp_path) == newer


def test_missing_anny_names_the_extra(monkeypatch, tmp_path):
    from kornia_tpose.body.anny import anny_body

    monkeypatch.setenv("KORNIA_TPOSE_CACHE", str(tmp_path))
    monkeypatch.setitem(sys.modules, "anny", None)  # import anny -> ImportError
    with pytest.raises(ImportError, match=r"pip install kornia-tpose\[anny\]"):
        anny_body(progress=False)
    assert ANNY_INSTALL_HINT == "pip install kornia-tpose[anny]"
