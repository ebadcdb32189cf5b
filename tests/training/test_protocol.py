"""The training protocol (benchmarks.table1) on a tiny configuration."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("pytorch_lightning")

from kornia_tpose.losses.composite import LossWeights  # noqa: E402
from kornia_tpose.training.lightning.protocol import ProtocolConfig, gap_closed, run_protocol  # noqa: E402
from kornia_tpose.training.synthetic.benchmark import SyntheticConfig  # noqa: E402


def _tiny(views=1, **kw):
    data = SyntheticConfig(train_subjects=2, test_subjects=1, clips_per_subject=2,
                           frames_per_clip=3, image_size=32, texture_resolution=32, seed=3,
                           views=views)
    return ProtocolConfig(**{"data": data, "seeds": 1, "steps": 3, "groups_per_batch": 2,
                             "texture_resolution": 16, "real_poses": 32, **kw})


def test_every_run_trains_exactly_its_steps_and_is_scored(synthetic_body_and_layout):
    body, layout = synthetic_body_and_layout
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = run_protocol(body, layout, _tiny())
    # no validation loop and a body in eval mode, both by design: Lightning is not to warn
    messages = [str(w.message) for w in caught]
    assert not [m for m in messages if "val_dataloader" in m or "eval mode" in m], messages
    for run in "abc":
        r = result["runs"][run]
        # the discriminator's own optimiser must not halve the regressor's updates
        assert r["steps"] == [3]
        assert all(v > 0 for v in r["mpjpe"] + r["pa_mpjpe"])
    summary = result["summary"]
    pa = summary["pa_mpjpe"]
    assert summary["gap_closed"] == pytest.approx((pa["a"] - pa["b"]) / (pa["a"] - pa["c"]))
    json.dumps(result, allow_nan=False)


def test_multiview_protocol_uses_the_views(synthetic_body_and_layout):
    body, layout = synthetic_body_and_layout
    config = _tiny(views=2, grouping="instant", runs=("b",),
                   weights={"b": LossWeights(mesh=1.0, texture=0.5)})
    result = run_protocol(body, layout, config)
    assert result["runs"]["b"]["steps"] == [3]
    with pytest.raises(ValueError, match="views"):
        _tiny(grouping="instant")


def test_gap_closed():
    assert gap_closed(100.0, 60.0, 20.0) == pytest.approx(0.5)


def test_benchmark_smoke(tmp_path):
    from benchmarks import table1

    assert table1.main(["--quick", "--body", "synthetic", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "results.json").read_text())
    assert set(report["protocols"]) == {"monocular", "multiview"}
    assert (tmp_path / "table1.png").stat().st_size > 1000
    assert "| monocular |" in (tmp_path / "table1.md").read_text()


_ORPHAN_PARENT = """
import multiprocessing, os, sys, time
from concurrent.futures import ProcessPoolExecutor
sys.path.insert(0, sys.argv[1])
from benchmarks.table1 import _stop_with_parent

if __name__ == "__main__":
    pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_stop_with_parent, initargs=(os.getpid(),))
    print(pool.submit(os.getpid).result(), flush=True)  # the worker is up
    pool.submit(time.sleep, 60)
    time.sleep(0.5)
    os._exit(0)  # dies as a killed process would: no executor shutdown
"""


def _running(pid):
    """Whether process ``pid`` runs (exists and is not a zombie waiting to be reaped)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl(PR_SET_PDEATHSIG)")
def test_table1_workers_end_with_their_parent(tmp_path):
    script = tmp_path / "parent.py"
    script.write_text(_ORPHAN_PARENT)
    root = str(Path(__file__).resolve().parents[2])
    done = subprocess.run([sys.executable, str(script), root], capture_output=True, text=True,
                          timeout=120, check=True)
    worker = int(done.stdout.split()[0])
    deadline = time.monotonic() + 20
    while _running(worker) and time.monotonic() < deadline:
        time.sleep(0.1)
    alive = _running(worker)
    if alive:
        os.kill(worker, signal.SIGKILL)
    assert not alive, "the worker outlived its parent"


def test_table1_keypoint_options_reach_the_benchmark_config():
    from benchmarks import table1

    for name in ("monocular", "multiview"):
        args = table1.build_parser().parse_args(
            ["--validation", "--keypoint-noise", "2.5", "--keypoint-dropout", "0.3"])
        data = table1.protocol_config(name, args).data
        assert (data.keypoint_noise, data.keypoint_dropout) == (2.5, 0.3)
        assert data.seed == table1.VALIDATION_SEED
        default = table1.protocol_config(name, table1.build_parser().parse_args([])).data
        assert (default.keypoint_noise, default.keypoint_dropout) == (1.0, 0.0)


def test_table1_regressor_option_reaches_the_protocol_config():
    from benchmarks import table1

    for name in ("monocular", "multiview"):
        parse = table1.build_parser().parse_args
        assert table1.protocol_config(name, parse([])).regressor == "keypoints"
        assert table1.protocol_config(name, parse(["--regressor", "image"])).regressor == "image"
