"""The group-aware sampler under Lightning's DDP: 2 CPU processes (gloo)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

pytest.importorskip("pytorch_lightning")

from tests.training.ddp_run import (  # noqa: E402
    EPOCHS,
    GROUPS,
    RESUME_BATCHES,
    RESUME_FROM,
    VIEWS,
)

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="DDP launch tested on Linux")
def test_two_processes_train_on_whole_disjoint_groups(tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT), os.environ.get("PYTHONPATH", "")]), CUDA_VISIBLE_DEVICES="",
        OMP_NUM_THREADS="1", PYTHONWARNINGS="ignore")
    env.pop("MASTER_PORT", None)
    env.pop("MASTER_ADDR", None)
    run = subprocess.run([sys.executable, str(ROOT / "tests/training/ddp_run.py"),
                          str(tmp_path)], env=env, capture_output=True, text=True,
                         timeout=240, cwd=tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    reports = [json.loads((tmp_path / f"rank{r}.json").read_text()) for r in (0, 1)]
    assert [r["rank"] for r in reports] == [0, 1]
    assert all(r["world_size"] == 2 for r in reports)
    per_rank = GROUPS // 2
    partitions = []
    for epoch in range(EPOCHS):
        seen = []
        for report in reports:
            batches = [b for b in report["batches"] if b["epoch"] == epoch]
            # the same number of batches on both ranks (else DDP would hang)
            assert len(batches) == per_rank
            groups = set()
            for batch in batches:  # one whole group per batch: all its views, once
                assert len(set(batch["group"])) == 1
                assert sorted(batch["frame"]) == list(range(VIEWS))
                groups.add(batch["group"][0])
            assert len(groups) == per_rank
            seen.append(frozenset(groups))
        assert not seen[0] & seen[1]  # disjoint across ranks
        partitions.append(tuple(seen))
    assert partitions[0] != partitions[1]  # reshuffled for the second epoch
    # each process draws its own real poses: rank r's stream starts from seed r
    for rank, report in enumerate(reports):
        expected = torch.rand(4, generator=torch.Generator().manual_seed(rank)).tolist()
        assert report["stream"] == expected
    # DDP averaged the gradients: both ranks end with the same weights
    assert reports[0]["weights"] == reports[1]["weights"]
    # the discriminator's gradients (its own backward, outside DDP's) are averaged too:
    # each rank scored its own real poses, yet both end with the same discriminator
    assert reports[0]["discriminator"] == reports[1]["discriminator"]
    # the checkpoints hold no body and both processes' random states
    saved = torch.load(tmp_path / "ckpt" / RESUME_FROM, weights_only=True)
    assert not [k for k in saved["state_dict"] if k.startswith("body.")]
    assert len(saved["kornia_tpose_random_state"]) == 2
    assert {k.split(".")[0] for k in saved["state_dict"]} == {"regressor", "discriminator"}
    # resumed from the middle of the second epoch, both processes train on the batches
    # the uninterrupted run had after that point and end with its weights, the
    # discriminator's included (the checkpoint holds rank 0's, which is every rank's)
    for rank, report in enumerate(reports):
        resumed = json.loads((tmp_path / f"resumed_rank{rank}.json").read_text())
        assert resumed["batches"] == report["batches"][RESUME_BATCHES:]
        assert resumed["weights"] == report["weights"]
        assert resumed["discriminator"] == report["discriminator"]


def test_lightning_refuses_to_put_its_distributed_sampler_under_the_group_sampler():
    """With ``use_distributed_sampler=True`` under DDP, Lightning rebuilds the loader
    around a DistributedSampler (which splits samples, not groups); for the group
    sampler it must refuse, naming the option, instead of splitting groups."""
    import torch
    from pytorch_lightning.trainer.states import RunningStage
    from pytorch_lightning.utilities.data import _update_dataloader

    from kornia_tpose.training.data.loader import ResumableDataLoader
    from kornia_tpose.training.data.sampler import GroupBatchSampler

    data = list(range(6))
    sampler = GroupBatchSampler([0, 0, 1, 1, 2, 2], frames_per_group=None)
    split = torch.utils.data.DistributedSampler(data, num_replicas=2, rank=0)
    for loader in (torch.utils.data.DataLoader(data, batch_sampler=sampler),
                   ResumableDataLoader(data, sampler)):
        with pytest.raises(TypeError, match=r"use_distributed_sampler=False"):
            _update_dataloader(loader, split, mode=RunningStage.TRAINING)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="DDP launch tested on Linux")
def test_validation_over_two_processes_is_the_mean_over_all_their_samples(
        tmp_path, synthetic_body_and_layout):
    # a validation set split between the processes (as a DistributedSampler splits it):
    # a process whose share has no 3D joints must still take part in the metrics' sum
    # (else the other one waits for it forever), and the scores are the means over all
    # the samples scored, not the mean of each process's mean
    import numpy as np

    from tests.training.ddp_validation_run import SHARES, WITHOUT_JOINTS, scene
    from tests.training.test_validation_metrics import _reference

    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT), os.environ.get("PYTHONPATH", "")]), CUDA_VISIBLE_DEVICES="",
        OMP_NUM_THREADS="1", PYTHONWARNINGS="ignore")
    env.pop("MASTER_PORT", None)
    env.pop("MASTER_ADDR", None)
    run = subprocess.run([sys.executable, str(ROOT / "tests/training/ddp_validation_run.py"),
                          str(tmp_path)], env=env, capture_output=True, text=True,
                         timeout=120, cwd=tmp_path)  # about 15 s; a deadlock hangs
    assert run.returncode == 0, run.stderr[-3000:]
    reports = [json.loads((tmp_path / f"val_rank{r}.json").read_text()) for r in (0, 1)]
    body, _ = synthetic_body_and_layout
    samples, rot6d, betas = scene(body)
    with torch.no_grad():
        pred = body(pose=rot6d, betas=betas, pose_type="rot6d").joints.double().numpy()
    for share, per_rank in SHARES.items():
        scored = [[i for batch in batches for i in batch if i not in WITHOUT_JOINTS]
                  for batches in per_rank]
        everyone = sorted(scored[0] + scored[1])
        gt = np.stack([samples[i].joints3d.double().numpy() for i in everyone])
        want_mpjpe, want_pa = _reference(pred[everyone], gt, np.ones(gt.shape[:2], bool))
        for report in reports:
            assert report[share]["val/mpjpe"] == pytest.approx(want_mpjpe, rel=1e-5), share
            assert report[share]["val/pa_mpjpe"] == pytest.approx(want_pa, rel=1e-4), share
        if all(scored):  # the mean of the processes' means would be another number
            means = [_reference(pred[s], np.stack([samples[i].joints3d.double().numpy()
                                                   for i in s]), np.ones((len(s), 24), bool))[0]
                     for s in scored]
            assert abs(np.mean(means) - want_mpjpe) > 1.0
