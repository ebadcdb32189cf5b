"""BodyBase: the named joint regressors SMPL and Anny share (one registration, one regression)."""

import pytest
import torch

from kornia_tpose.body.base import BodyBase
from kornia_tpose.body.smpl import SMPL
from kornia_tpose.body.synthetic import synthetic_smpl


def test_registered_regressor_is_a_buffer_and_a_plain_product(generator):
    model = synthetic_smpl(dtype=torch.float64)
    matrix = torch.rand(5, model.num_vertices, generator=generator, dtype=torch.float64)
    model.add_joint_regressor("five", matrix)
    model.add_joint_regressor("five", 2 * matrix)  # replaced, not listed twice
    assert model.joint_regressor_names == ["five"]
    assert "regressor_five" in model.state_dict()
    vertices = torch.rand(3, model.num_vertices, 3, generator=generator, dtype=torch.float64)
    expected = torch.stack([2 * matrix @ v for v in vertices])  # a loop over the batch
    torch.testing.assert_close(model.regress_joints(vertices, "five"), expected)
    # the regressor follows the model's dtype moves
    assert model.float().regress_joints(vertices.float(), "five").dtype == torch.float32


def test_unknown_name_lists_the_known_ones():
    model = synthetic_smpl()
    assert isinstance(model, BodyBase) and issubclass(SMPL, BodyBase)
    with pytest.raises(KeyError, match=r"regressor_name: no joint regressor named 'h36m'.*"
                                       r"known: \[\].*add_joint_regressor"):
        model.regress_joints(torch.zeros(1, model.num_vertices, 3), "h36m")


def test_vertices_are_checked_against_the_mesh():
    model = synthetic_smpl()
    model.add_joint_regressor("one", torch.ones(1, model.num_vertices))
    with pytest.raises(ValueError, match="vertices"):
        model.regress_joints(torch.zeros(1, model.num_vertices + 1, 3), "one")
