"""The BodyModel protocol: the library's bodies satisfy it, other objects are named."""

import pytest
import torch

from kornia_tpose.body import SMPL, BodyModel, check_body_model
from kornia_tpose.body.synthetic import synthetic_smpl
from kornia_tpose.training.fitting.fit import fit_frames


def test_the_synthetic_smpl_is_a_body_model():
    body = synthetic_smpl()
    assert isinstance(body, SMPL) and isinstance(body, BodyModel)
    check_body_model(body)


def test_a_user_body_with_the_members_is_accepted():
    class Mine(torch.nn.Module):
        num_joints, num_betas = 2, 1
        faces = torch.zeros(1, 3, dtype=torch.int64)
        parents = torch.tensor([-1, 0])
        joint_regressor_names: list[str] = []

        def regress_joints(self, vertices, regressor_name):
            raise KeyError(regressor_name)

        def forward(self, *, pose, betas=None, transl=None, pose_type="axis_angle",
                    rot6d_layout="interleaved"):
            raise NotImplementedError

    assert isinstance(Mine(), BodyModel)
    check_body_model(Mine())


def test_missing_members_are_named():
    class Half(torch.nn.Module):
        num_joints = 24

    with pytest.raises(TypeError, match=r"body: expected a body model .* got Half without "
                                        r"num_betas, faces, parents"):
        check_body_model(Half())
    assert not isinstance(Half(), BodyModel)
    images = torch.zeros(1, 3, 8, 8)
    with pytest.raises(TypeError, match="body: expected a body model"):
        fit_frames(Half(), images, torch.zeros(1, 24, 2), torch.ones(1, 24),
                   torch.zeros(1, dtype=torch.int64), list(range(24)))
