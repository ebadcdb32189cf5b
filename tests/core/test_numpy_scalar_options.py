"""Scalar options given as numpy numbers (read from an ``.npz`` or a numpy config) are
taken as the Python numbers they equal, at every layer that checks its options through
:mod:`kornia_tpose.core.check`; numpy bools and arrays are refused as Python bools are."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from kornia_tpose.losses import camera_scale_loss, strided_vertex_ids
from kornia_tpose.render.io import encode_image
from kornia_tpose.training.data.sampler import GroupBatchSampler


def test_vertex_ids_and_camera_scale():
    assert torch.equal(strided_vertex_ids(np.int64(10), np.int32(4)), strided_vertex_ids(10, 4))
    scale = torch.tensor([0.1, 0.9])
    assert torch.equal(camera_scale_loss(scale, sharpness=np.float32(10.0)),
                       camera_scale_loss(scale, sharpness=10.0))
    with pytest.raises(ValueError, match=r"^count: expected an integer >= 0, got np.float64"):
        strided_vertex_ids(10, np.float64(4.0))
    with pytest.raises(ValueError, match=r"^sharpness: expected a finite positive number"):
        camera_scale_loss(scale, sharpness=np.bool_(True))


def test_image_scale():
    image = torch.rand(3, 4, 5)
    assert encode_image(image, scale=np.int64(2)) == encode_image(image, scale=2)
    with pytest.raises(ValueError, match=r"^scale: expected an integer >= 1"):
        encode_image(image, scale=np.int64(0))


def test_sampler_state_from_numpy():
    sampler = GroupBatchSampler([0, 0, 1, 1], [0, 1, 0, 1], frames_per_group=2,
                                groups_per_batch=1, seed=0)
    sampler.load_state_dict({"epoch": np.int64(3), "batches": np.int64(1)})
    assert type(sampler.epoch) is int and sampler.epoch == 3
    with pytest.raises(ValueError, match=r"^state\['epoch'\]: expected an integer >= 0"):
        sampler.load_state_dict({"epoch": np.float64(3.0), "batches": 0})
