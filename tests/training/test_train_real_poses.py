"""``kornia-tpose train``'s pool of real poses has one home: ``protocol.make_real_poses``.

The training page's recipe for loading a ``train`` checkpoint to go on training gives
the pool again; it calls the function the command calls, so the two cannot drift.
"""

import re
from pathlib import Path

import pytest
import torch

pytest.importorskip("pytorch_lightning")

from kornia_tpose.cli import main  # noqa: E402
from kornia_tpose.training.lightning.protocol import make_real_poses  # noqa: E402
from kornia_tpose.training.synthetic.motion import random_poses  # noqa: E402
from tests.training.test_train_command import _recording_module  # noqa: E402

_SMALL = ["--body", "synthetic", "--subjects", "1", "--image-size", "8",
          "--groups-per-batch", "1", "--checkpoint-every", "1"]


def test_the_command_trains_with_make_real_poses_of_its_seed(tmp_path, monkeypatch):
    monkeypatch.setenv("KORNIA_TPOSE_CACHE", str(tmp_path / "cache"))
    built = _recording_module(monkeypatch)
    assert main(["train", *_SMALL, "--steps", "1", "--seed", "3",
                 "--out", str(tmp_path / "run")]) == 0
    module = built[-1]
    pool = make_real_poses(module.body, 3)
    assert torch.equal(module.real_poses.pose, pool.pose)
    assert torch.equal(module.real_poses.betas, pool.betas)
    # the documented settings, drawn independently: 2000 poses of the pool's generator
    # (seeded 10_000 + seed), then betas of standard deviation 0.8
    generator = torch.Generator().manual_seed(10_003)
    poses = random_poses(2000, generator)
    betas = 0.8 * torch.randn(2000, module.body.num_betas, generator=generator)
    assert torch.equal(pool.pose, poses[:, 1:])  # the pool keeps the non-root joints
    assert torch.equal(pool.betas, betas)


def test_the_documented_recipe_calls_it():
    page = (Path(__file__).parents[2] / "docs" / "training.rst").read_text()
    recipes = [block for block in re.split(r"\n(?=\S)", page)
               if "load_from_checkpoint(" in block and "discriminator=" in block
               and "import" in block]
    assert recipes, "the training page's load_from_checkpoint recipe"
    for recipe in recipes:
        assert "real_poses=make_real_poses(body, " in recipe
        assert "real_pose_pool(" not in recipe
