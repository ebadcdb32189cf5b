"""A 'regressor' that answers fixed parameters whatever its input (the wiring tests')."""

import torch

from kornia_tpose.geometry.rotations import rot6d_to_rotmat
from kornia_tpose.models.regressor import RegressorOutput


class Oracle(torch.nn.Module):
    """Returns ``rot6d``, ``betas`` and ``camera`` (e.g. the ground truth of a batch).

    A dummy parameter keeps the output in the autograd graph, so an optimiser and
    Lightning accept it.
    """

    def __init__(self, rot6d, betas, camera):
        super().__init__()
        self.rot6d, self.betas, self.camera = rot6d, betas, camera
        self.dummy = torch.nn.Parameter(torch.zeros(()))

    def forward(self, *inputs):
        rot6d = self.rot6d + 0 * self.dummy
        return RegressorOutput(rot6d=rot6d, rotmats=rot6d_to_rotmat(rot6d), betas=self.betas,
                               camera=self.camera, iterations=[])
