import pytest
import torch
from scipy.spatial.transform import Rotation

from kornia_tpose.core.check import ShapeError
from kornia_tpose.losses import mesh_consistency_loss, meshes_in_first_view
from kornia_tpose.losses.mesh_consistency import MeshConsistencyLoss


def _rotations(n, seed):
    return torch.from_numpy(Rotation.random(n, random_state=seed).as_matrix())


def test_canonical_meshes_match_naive_loop(dtype, device):
    g = torch.Generator().manual_seed(0)
    verts = torch.randn(6, 20, 3, generator=g).to(dtype=dtype, device=device)
    group = torch.tensor([0, 1, 0, 0, 1, 2])
    loss = mesh_consistency_loss(verts, group.to(device))
    terms = [
        (verts[i] - verts[j]).abs().mean()
        for i in range(6)
        for j in range(i + 1, 6)
        if group[i] == group[j]
    ]
    torch.testing.assert_close(loss, torch.stack(terms).mean())


def test_convention_first_view_frame():
    # one world mesh seen by 3 calibrated cameras (X_cam = R X_world + t): moved into
    # the first view's frame, every view gives the first camera's coordinates
    world = torch.randn(1, 15, 3, dtype=torch.float64)
    rot = _rotations(3, 1)
    trans = torch.randn(3, 3, dtype=torch.float64)
    cams = world @ rot.transpose(1, 2) + trans[:, None]
    moved = meshes_in_first_view(cams, torch.tensor([4, 4, 4]), rot, trans)
    for b in range(3):
        torch.testing.assert_close(moved[b], cams[0])
    assert float(mesh_consistency_loss(cams, torch.tensor([4, 4, 4]), rotation=rot,
                                       translation=trans)) < 1e-12
    # without the extrinsics the posed meshes disagree
    assert float(mesh_consistency_loss(cams, torch.tensor([4, 4, 4]))) > 0.1


def test_extrinsics_with_unknown_translation_and_centering():
    world = torch.randn(1, 15, 3, dtype=torch.float64)
    rot = _rotations(2, 2)
    cams = world @ rot.transpose(1, 2) + torch.randn(2, 1, 3, dtype=torch.float64)
    group = torch.tensor([0, 0])
    assert float(mesh_consistency_loss(cams, group, rotation=rot)) > 1e-3
    assert float(mesh_consistency_loss(cams, group, rotation=rot, center=True)) < 1e-12


@pytest.mark.parametrize("penalty", ["l1", "l2", "charbonnier"])
def test_gradcheck_with_extrinsics(penalty):
    verts = torch.randn(4, 5, 3, dtype=torch.float64, requires_grad=True)
    rot = _rotations(4, 3)
    trans = torch.randn(4, 3, dtype=torch.float64)
    group = torch.tensor([0, 0, 1, 1])
    assert torch.autograd.gradcheck(
        lambda v: mesh_consistency_loss(
            v, group, rotation=rot, translation=trans, penalty=penalty, eps=0.1
        ),
        (verts,),
    )


def test_single_view_groups_zero_and_module():
    verts = torch.randn(3, 5, 3, requires_grad=True)
    loss = MeshConsistencyLoss(center=True)(verts, torch.tensor([0, 1, 2]))
    loss.backward()
    assert float(loss.detach()) == 0.0 and bool((verts.grad == 0).all())


def test_bad_input():
    verts = torch.randn(4, 5, 3)
    group = torch.tensor([0, 0, 1, 1])
    with pytest.raises(ShapeError, match="group"):
        mesh_consistency_loss(verts, torch.tensor([0, 1]))
    with pytest.raises(ShapeError, match="rotation"):
        mesh_consistency_loss(verts, group, rotation=torch.eye(3).repeat(3, 1, 1))
    with pytest.raises(ValueError, match="translation"):
        mesh_consistency_loss(verts, group, translation=torch.zeros(4, 3))
    with pytest.raises(ShapeError, match="vertices"):
        mesh_consistency_loss(torch.randn(4, 5, 2), group)


def test_convention_posed_body_meshes_are_compared_about_their_root():
    # three views of one posed synthetic SMPL body (rotation-only extrinsics: yaw 0, 90,
    # 180 degrees); the body rotates about its root joint, which is not at the origin
    from kornia_tpose.body.synthetic import synthetic_smpl

    body = synthetic_smpl()
    g = torch.Generator().manual_seed(0)
    pose = 0.3 * torch.randn(1, 24, 3, generator=g, dtype=torch.float64)
    views = torch.tensor(Rotation.from_euler("y", [[0], [90], [180]], degrees=True).as_matrix())
    root = torch.tensor(Rotation.from_rotvec(pose[0, 0].numpy()).as_matrix())
    poses = pose.repeat(3, 1, 1)
    poses[:, 0] = torch.tensor(Rotation.from_matrix((views @ root).numpy()).as_rotvec())
    out = body.to(torch.float64)(pose=poses, betas=0.5 * torch.ones(3, 10, dtype=torch.float64))
    group = torch.zeros(3, dtype=torch.long)
    about_root = out.vertices - out.joints[:, :1]
    assert float(mesh_consistency_loss(about_root, group, rotation=views)) < 1e-9
    assert float(mesh_consistency_loss(out.vertices, group, rotation=views, center=True)) < 1e-9
    # the vertices as the body gives them differ by more than the views' rotations
    assert float(mesh_consistency_loss(out.vertices, group, rotation=views)) > 1e-3
