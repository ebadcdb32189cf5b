"""The training protocol (benchmarks.table1) on a tiny configuration."""

import json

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
    result = run_protocol(body, layout, _tiny())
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
