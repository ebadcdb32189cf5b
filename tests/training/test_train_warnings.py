"""``kornia-tpose train``: no Lightning warning the user cannot act on, every other one shown.

The three warnings a small run and its resume printed: torch's deprecation of
``LeafSpec`` (Lightning's own use of it), "The number of training batches (B) is
smaller than the logging interval" (Lightning's ``log_every_n_steps=50`` on small
data) and, resuming into the run's folder, "Checkpoint directory ... exists and is not
empty".
"""

import warnings

import pytest

pytest.importorskip("pytorch_lightning")

from kornia_tpose.cli import main  # noqa: E402
from kornia_tpose.training.commands import train as train_command  # noqa: E402
from kornia_tpose.training.data.sampler import GroupBatchSampler  # noqa: E402
from kornia_tpose.training.lightning.module import TexturePoseModule  # noqa: E402

#: The smallest run (a few seconds on the CPU), as test_train_command_checkpoints's.
_SMALL = ["--body", "synthetic", "--subjects", "1", "--image-size", "8", "--groups-per-batch",
          "1", "--checkpoint-every", "1"]

#: The starts of the three warnings.
_NOISE = ("`isinstance(treespec, LeafSpec)` is deprecated",
          "is smaller than the logging interval",
          "exists and is not empty")


def _shown(recwarn, capsys) -> list[str]:
    """Every warning message recorded, and what went to stderr."""
    return [str(w.message) for w in recwarn] + [capsys.readouterr().err]


def test_a_small_run_and_its_resume_show_only_real_warnings(tmp_path, recwarn, capsys,
                                                            monkeypatch):
    """None of the three in the run nor in its resume into the same folder; a warning of
    the training (any category, a ``FutureWarning`` and a ``UserWarning`` here) still
    comes through, in both."""
    start = TexturePoseModule.on_train_start

    def warn_then_start(self):
        warnings.warn("a real warning of the training", UserWarning, stacklevel=1)
        warnings.warn("a real deprecation of the training", FutureWarning, stacklevel=1)
        return start(self)

    monkeypatch.setattr(TexturePoseModule, "on_train_start", warn_then_start)
    out = tmp_path / "run"
    assert main(["train", *_SMALL, "--steps", "2", "--out", str(out)]) == 0
    first = _shown(recwarn, capsys)
    recwarn.clear()
    middle = out / "checkpoints" / "last.ckpt"
    assert main(["train", *_SMALL, "--steps", "3", "--out", str(out),
                 "--resume", str(middle)]) == 0
    resumed = _shown(recwarn, capsys)
    for shown in (first, resumed):
        assert [m for m in shown if any(noise in m for noise in _NOISE)] == []
        assert "a real warning of the training" in shown
        assert "a real deprecation of the training" in shown


def test_a_data_folder_run_without_validation_data_says_nothing_of_it(data, tmp_path,
                                                                       recwarn, capsys):
    """No validation without --val-data is by design (results.json says so): Lightning's
    "Skipping val loop" is not shown, nor the three above."""
    out = tmp_path / "run"
    assert main(["train", "--body", "synthetic", "--data", str(data), "--image-size", "8",
                 "--groups-per-batch", "1", "--steps", "1", "--out", str(out)]) == 0
    shown = _shown(recwarn, capsys)
    assert [m for m in shown if any(n in m for n in (*_NOISE, "Skipping val loop"))] == []


def test_the_filters_stay_in_the_command():
    """After a run, torch's LeafSpec warning is shown again (no global filter)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with train_command._without_lightning_noise():
            warnings.warn(train_command._LEAFSPEC_WARNING + " ...", FutureWarning, stacklevel=1)
            warnings.warn(train_command._LEAFSPEC_WARNING + " ...", UserWarning,  # other kind
                          stacklevel=1)
        warnings.warn(train_command._LEAFSPEC_WARNING + " ...", FutureWarning, stacklevel=1)
    assert [w.category for w in caught] == [UserWarning, FutureWarning]


@pytest.mark.parametrize("groups, per_batch, devices, expected", [
    (6, 2, 1, 3),      # 6 groups, 2 a batch: 3 batches an epoch
    (7, 2, 1, 4),      # the last batch holds one group (not dropped)
    (6, 2, 2, 2),      # 3 groups a process: 2 batches
    (120, 2, 1, 50),   # 60 batches: Lightning's default interval
    (1, 1, 2, 1),      # too few groups for the processes: the sampler says so later
])
def test_the_log_interval_is_at_most_an_epoch(groups, per_batch, devices, expected):
    sampler = GroupBatchSampler(list(range(groups)), frames_per_group=None,
                                groups_per_batch=per_batch)
    assert train_command._log_interval(sampler, devices) == expected
    assert sampler.num_replicas is None and sampler.rank is None  # left as it was
