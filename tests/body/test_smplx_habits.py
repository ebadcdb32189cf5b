"""What smplx users expect: its pose keywords, its vertex joints, the keypoint maps,
SPIN's extra regressors and the models folder by gender, each against smplx itself."""

from __future__ import annotations

import re
import shutil

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from kornia_tpose.body.io import find_smpl_file
from kornia_tpose.body.joints import (
    COCO17_JOINT_NAMES,
    OPENPOSE25_JOINT_NAMES,
    SMPL45_JOINT_NAMES,
    SMPL45_TO_COCO17,
    SMPL45_TO_OPENPOSE25,
    SMPL_VERTEX_IDS,
    SMPL_VERTEX_JOINT_NAMES,
    load_joint_regressor,
    select_vertex_joints,
)
from kornia_tpose.body.smpl import SMPL
from kornia_tpose.body.synthetic import write_synthetic_model
from kornia_tpose.core.check import ShapeError

smplx = pytest.importorskip("smplx")
from smplx.joint_names import JOINT_NAMES as SMPLX_JOINT_NAMES  # noqa: E402
from smplx.lbs import vertices2joints  # noqa: E402
from smplx.vertex_ids import vertex_ids as SMPLX_VERTEX_IDS  # noqa: E402

TOL = {torch.float32: 1e-5, torch.float64: 1e-9}
# smplx's key for each of our vertex-joint names (its vertex_ids dict uses short keys)
_SMPLX_KEY = {
    "nose": "nose", "right_eye": "reye", "left_eye": "leye", "right_ear": "rear",
    "left_ear": "lear", "left_big_toe": "LBigToe", "left_small_toe": "LSmallToe",
    "left_heel": "LHeel", "right_big_toe": "RBigToe", "right_small_toe": "RSmallToe",
    "right_heel": "RHeel", "left_thumb": "lthumb", "left_index": "lindex",
    "left_middle": "lmiddle", "left_ring": "lring", "left_pinky": "lpinky",
    "right_thumb": "rthumb", "right_index": "rindex", "right_middle": "rmiddle",
    "right_ring": "rring", "right_pinky": "rpinky",
}  # fmt: skip
# the synthetic mesh lacks SMPL's vertex ids: smplx compares on the kinematic joints
_NO_EXTRA = {"vertex_ids": dict.fromkeys(["nose", "reye", "leye", "rear", "lear"], 0),
             "use_hands": False, "use_feet_keypoints": False}


def _case(seed, batch, dtype):
    rng = np.random.default_rng(seed)
    aa = rng.normal(size=(batch, 24, 3)) * 0.5
    rotmats = Rotation.from_rotvec(aa.reshape(-1, 3)).as_matrix().reshape(batch, 24, 3, 3)
    betas = rng.normal(size=(batch, 10))
    as_t = lambda x: torch.as_tensor(x, dtype=dtype)  # noqa: E731
    return as_t(aa), as_t(rotmats), as_t(betas)


def _smplx(ref, rotmats, betas, **kwargs):
    """smplx's output from scipy's rotation matrices (smplx's own Rodrigues adds 1e-8 to
    every angle, too much for a float64 comparison)."""
    return ref(global_orient=rotmats[:, :1], body_pose=rotmats[:, 1:], betas=betas,
               pose2rot=False, **kwargs)


def _six(rotmats, layout):
    """6D by hand: the first two columns, interleaved (row-major) or one after the other."""
    a, b = rotmats[..., :, 0], rotmats[..., :, 1]
    if layout == "interleaved":
        return torch.stack([a, b], dim=-1).flatten(-2)
    return torch.cat([a, b], dim=-1)


# ------------------------------------------------------------- forward keywords
@pytest.mark.parametrize("form", ["axis_angle_flat", "axis_angle", "rotmat", "rotmat_flat",
                                  "rot6d_interleaved", "rot6d_columns"])
def test_smplx_keywords_match_smplx(form, dtype, model_files, fake_chumpy):
    ours = SMPL.from_file(model_files.pkl, dtype=dtype)
    ref = smplx.SMPL(model_path=str(model_files.pkl), dtype=dtype, **_NO_EXTRA)
    aa, rotmats, betas = _case(1, 3, dtype)
    if form == "axis_angle_flat":  # smplx's own (B, 3) and (B, 69)
        kw = {"global_orient": aa[:, 0], "body_pose": aa[:, 1:].reshape(3, 69)}
    elif form == "axis_angle":
        kw = {"global_orient": aa[:, :1], "body_pose": aa[:, 1:]}
    elif form == "rotmat":  # SPIN's call: pred_rotmat[:, 0].unsqueeze(1), pred_rotmat[:, 1:]
        kw = {"global_orient": rotmats[:, :1], "body_pose": rotmats[:, 1:],
              "pose_type": "rotmat"}
    elif form == "rotmat_flat":
        kw = {"global_orient": rotmats[:, 0], "body_pose": rotmats[:, 1:].reshape(3, 207),
              "pose_type": "rotmat"}
    else:
        layout = form.split("_")[1]
        six = _six(rotmats, layout)
        kw = {"global_orient": six[:, 0], "body_pose": six[:, 1:], "pose_type": "rot6d",
              "rot6d_layout": layout}
    out = ours(betas=betas, **kw)
    exp = _smplx(ref, rotmats, betas)
    assert (out.vertices - exp.vertices).abs().max().item() <= TOL[dtype]
    assert (out.joints - exp.joints[:, :24]).abs().max().item() <= TOL[dtype]


@pytest.mark.parametrize("missing", ["global_orient", "body_pose"])
def test_a_missing_smplx_keyword_is_the_identity_as_in_smplx(missing, model_files,
                                                             fake_chumpy):
    # float32: smplx turns its default zero pose into matrices with its own Rodrigues
    ours = SMPL.from_file(model_files.pkl)
    ref = smplx.SMPL(model_path=str(model_files.pkl), batch_size=2, **_NO_EXTRA)
    aa, _, betas = _case(2, 2, torch.float32)
    given = {"global_orient": aa[:, 0], "body_pose": aa[:, 1:].reshape(2, 69)}
    given.pop(missing)
    out = ours(betas=betas, **given)
    exp = ref(betas=betas, **given)
    assert (out.vertices - exp.vertices).abs().max().item() <= TOL[torch.float32]


def test_smplx_keywords_errors(model_files):
    ours = SMPL.from_file(model_files.npz)
    aa = torch.zeros(2, 24, 3)
    with pytest.raises(ValueError, match="either pose .* or smplx's global_orient"):
        ours(pose=aa, global_orient=aa[:, 0])
    with pytest.raises(ValueError, match="pose: expected pose .* global_orient and/or "
                                         "body_pose"):
        ours(betas=torch.zeros(2, 10))
    with pytest.raises(ShapeError, match="body_pose"):
        ours(global_orient=aa[:, 0], body_pose=aa[:, 2:])
    with pytest.raises(ShapeError, match="body_pose: expected the batch size of "
                                         "global_orient \\(2\\), got 3"):
        ours(global_orient=aa[:, 0], body_pose=torch.zeros(3, 23, 3))
    with pytest.raises(ShapeError, match="global_orient"):
        ours(global_orient=torch.zeros(2, 3), pose_type="rotmat")
    with pytest.raises(ValueError, match="global_orient \\(pose_type='rotmat'\\)"):
        ours(global_orient=torch.zeros(2, 1, 3, 3), pose_type="rotmat")  # not a rotation
    with pytest.raises(TypeError, match="global_orient: expected dtype"):
        ours(global_orient=torch.zeros(2, 3, dtype=torch.float64))


# --------------------------------------------------------------- vertex joints
def test_vertex_joint_table_is_smplx_s():
    """Our names, order and official SMPL vertex ids against smplx's own tables."""
    assert len(SMPL_VERTEX_JOINT_NAMES) == 21
    start = SMPLX_JOINT_NAMES.index("nose")
    assert tuple(SMPLX_JOINT_NAMES[start:start + 21]) == SMPL_VERTEX_JOINT_NAMES
    assert {name: SMPLX_VERTEX_IDS["smplh"][_SMPLX_KEY[name]] for name in
            SMPL_VERTEX_JOINT_NAMES} == dict(SMPL_VERTEX_IDS)
    assert SMPL45_JOINT_NAMES[:24] == tuple(SMPLX_JOINT_NAMES[:22]) + ("left_hand",
                                                                      "right_hand")


def test_vertex_joints_match_smplx_45_joints(dtype, model_files, fake_chumpy):
    # the synthetic mesh has 5312 vertices: ids of our choosing stand in for SMPL's
    ids = dict(zip(SMPL_VERTEX_JOINT_NAMES,
                   np.random.default_rng(0).choice(5312, 21, replace=False).tolist()))
    ours = SMPL.from_file(model_files.pkl, vertex_joints=ids, dtype=dtype)
    ref = smplx.SMPL(model_path=str(model_files.pkl), dtype=dtype,
                     vertex_ids={_SMPLX_KEY[k]: v for k, v in ids.items()})
    aa, rotmats, betas = _case(3, 4, dtype)
    transl = torch.randn(4, 3, dtype=dtype)
    out = ours(pose=aa, betas=betas, transl=transl)
    exp = _smplx(ref, rotmats, betas, transl=transl)
    assert exp.joints.shape == (4, 45, 3) and out.joints.shape == (4, 45, 3)
    assert (out.joints - exp.joints).abs().max().item() <= TOL[dtype]
    assert tuple(ours.joint_names) == SMPL45_JOINT_NAMES
    assert ours.num_joints == 24  # the rotations it takes
    # the canonical joints: the same vertices without the global orientation / translation
    assert torch.equal(out.canonical_joints[:, 24:],
                       out.canonical_vertices[:, list(ids.values())])
    assert "vertex_joints=21" in repr(ours)


def test_vertex_joints_errors(model_files):
    with pytest.raises(ValueError, match="vertex_joints: the vertex of 'right_eye' must be "
                                         "an index in \\[0, 5312\\).*6260"):
        SMPL.from_file(model_files.npz, vertex_joints=SMPL_VERTEX_IDS)
    with pytest.raises(ValueError, match="vertex_joints: expected names other than"):
        SMPL.from_file(model_files.npz, vertex_joints={"pelvis": 3})
    with pytest.raises(TypeError, match="vertex_joints: expected a mapping"):
        SMPL.from_file(model_files.npz, vertex_joints=[1, 2])
    with pytest.raises(ValueError, match="vertex_ids: expected vertex indices in"):
        select_vertex_joints(torch.zeros(1, 4, 3), [4])


def test_select_vertex_joints_indexes_vertices():
    vertices = torch.randn(2, 7, 3)
    out = select_vertex_joints(vertices, {"a": 5, "b": 0})
    assert torch.equal(out[:, 0], vertices[:, 5]) and torch.equal(out[:, 1], vertices[:, 0])
    for ids in ([5, 0], np.array([5, 0]), torch.tensor([5, 0], dtype=torch.int32)):
        assert torch.equal(select_vertex_joints(vertices, ids), out)


@pytest.mark.parametrize("ids, got", [
    ({"a": 1.5}, "1.5"), ([True], "True"), (np.array([0.0, 2.0]), "np.float64(0.0)"),
    (torch.tensor([1.0]), "torch.float32"),
])
def test_select_vertex_joints_refuses_indices_that_are_not_integers(ids, got):
    # a float index would be truncated to another vertex, silently
    with pytest.raises(TypeError, match=rf"^vertex_ids: expected integer vertex indices, "
                                        rf"got {re.escape(got)}$"):
        select_vertex_joints(torch.zeros(1, 4, 3), ids)


# ------------------------------------------------------------- keypoint maps
# SPIN's JOINT_MAP for its 25 OpenPose joints (constants.py), written out by hand.
_SPIN_OPENPOSE = (24, 12, 17, 19, 21, 16, 18, 20, 0, 2, 5, 8, 1, 4, 7, 25, 26, 27, 28, 29,
                  30, 31, 32, 33, 34)


def test_openpose25_map_is_spins():
    assert len(OPENPOSE25_JOINT_NAMES) == 25 and SMPL45_TO_OPENPOSE25 == _SPIN_OPENPOSE


def test_coco17_map_takes_the_joint_of_the_same_name():
    assert len(COCO17_JOINT_NAMES) == 17 and len(SMPL45_TO_COCO17) == 17
    for name, index in zip(COCO17_JOINT_NAMES, SMPL45_TO_COCO17):
        assert SMPL45_JOINT_NAMES[index] == name
    # the OpenPose keypoints that COCO has too are the same SMPL joints
    for name, index in zip(OPENPOSE25_JOINT_NAMES, SMPL45_TO_OPENPOSE25):
        if name in COCO17_JOINT_NAMES:
            assert SMPL45_TO_COCO17[COCO17_JOINT_NAMES.index(name)] == index


# --------------------------------------------------- SPIN's regressor files
@pytest.mark.parametrize("layout,rows", [("spin_extra", 9), ("h36m", 17)])
def test_spin_regressor_files_match_smplx_vertices2joints(layout, rows, tmp_path,
                                                          model_files, fake_chumpy):
    rng = np.random.default_rng(rows)
    matrix = np.zeros((rows, 5312))
    for k in range(rows):  # a few vertices per joint, weights summing to one, like SPIN's
        cols = rng.choice(5312, 6, replace=False)
        matrix[k, cols] = rng.dirichlet(np.ones(6))
    name = "J_regressor_extra.npy" if layout == "spin_extra" else "J_regressor_h36m.npy"
    np.save(tmp_path / name, matrix)
    loaded = load_joint_regressor(tmp_path / name, 5312, layout=layout)
    assert loaded.shape == (rows, 5312) and np.array_equal(loaded, matrix)
    ours = SMPL.from_file(model_files.pkl, dtype=torch.float64)
    ours.add_joint_regressor(layout, tmp_path / name)
    ref = smplx.SMPL(model_path=str(model_files.pkl), dtype=torch.float64, **_NO_EXTRA)
    aa, rotmats, betas = _case(5, 3, torch.float64)
    out = ours(pose=aa, betas=betas)
    exp = _smplx(ref, rotmats, betas)
    expected = vertices2joints(torch.as_tensor(matrix), exp.vertices)
    got = ours.regress_joints(out.vertices, layout)
    assert (got - expected).abs().max().item() <= 1e-9


def test_regressor_layout_errors(tmp_path):
    np.save(tmp_path / "J_regressor_extra.npy", np.zeros((17, 10)))
    with pytest.raises(ValueError, match="expected the 9 joints of layout 'spin_extra'.*"
                                         "got a regressor of 17 rows"):
        load_joint_regressor(tmp_path / "J_regressor_extra.npy", layout="spin_extra")
    with pytest.raises(ValueError, match="layout"):
        load_joint_regressor(tmp_path / "J_regressor_extra.npy", layout="lsp")


# ------------------------------------------------------- the models folder
@pytest.fixture(scope="module")
def models_folder(tmp_path_factory):
    """``models/smpl/SMPL_{NEUTRAL,MALE,FEMALE}.pkl`` as smplx users keep them."""
    root = tmp_path_factory.mktemp("models")
    (root / "smpl").mkdir()
    for gender in ("neutral", "male", "female"):
        paths = write_synthetic_model(root / "written", gender=gender)
        shutil.copy(paths.pkl, root / "smpl" / f"SMPL_{gender.upper()}.pkl")
    return root


@pytest.mark.parametrize("gender", ["neutral", "male", "female"])
@pytest.mark.parametrize("sub", [False, True])
def test_from_folder_matches_smplx_create(gender, sub, models_folder, fake_chumpy):
    folder = models_folder / "smpl" if sub else models_folder
    ours = SMPL.from_folder(folder, gender, dtype=torch.float64)
    ref = smplx.create(str(models_folder), model_type="smpl", gender=gender,
                       dtype=torch.float64, **_NO_EXTRA)
    aa, rotmats, betas = _case(7, 2, torch.float64)
    out = ours(pose=aa, betas=betas)
    exp = _smplx(ref, rotmats, betas)
    assert (out.vertices - exp.vertices).abs().max().item() <= 1e-9


def test_genders_are_different_bodies(models_folder):
    neutral = SMPL.from_folder(models_folder).v_template
    assert not torch.allclose(neutral, SMPL.from_folder(models_folder, "male").v_template)
    assert find_smpl_file(models_folder, "FEMALE").name == "SMPL_FEMALE.pkl"


def test_from_folder_errors(tmp_path, models_folder):
    with pytest.raises(ValueError, match="gender: expected one of"):
        SMPL.from_folder(models_folder, "child")
    (tmp_path / "smpl").mkdir()
    (tmp_path / "smpl" / "SMPL_MALE.pkl").write_bytes(b"")
    with pytest.raises(FileNotFoundError, match="no SMPL model of gender 'female'.*"
                                                "SMPL_MALE.pkl"):
        SMPL.from_folder(tmp_path, "female")
    with pytest.raises(FileNotFoundError, match="is not a folder"):
        SMPL.from_folder(tmp_path / "absent")


def test_smplx_keywords_and_vertex_joints_on_the_device(device, model_files):
    ids = {"nose": 10, "left_heel": 4000}
    cpu = SMPL.from_file(model_files.npz, vertex_joints=ids, dtype=torch.float64)
    moved = SMPL.from_file(model_files.npz, vertex_joints=ids, dtype=torch.float64).to(device)
    aa, _, betas = _case(8, 2, torch.float64)
    ref = cpu(global_orient=aa[:, 0], body_pose=aa[:, 1:], betas=betas)
    out = moved(global_orient=aa[:, 0].to(device), body_pose=aa[:, 1:].to(device),
                betas=betas.to(device))
    assert out.joints.shape == (2, 26, 3) and out.joints.device.type == device.type
    torch.testing.assert_close(out.joints.cpu(), ref.joints, rtol=0, atol=1e-9)
    torch.testing.assert_close(out.joints[:, 24:].cpu(), ref.vertices[:, [10, 4000]],
                               rtol=0, atol=1e-9)
