"""``kornia-tpose fit``: clear one-line errors (exit 2) and outputs that are never lost."""

import json
import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from kornia_tpose import cli
from kornia_tpose.core.check import ValueCheckError, value_checks
from kornia_tpose.training.commands import fit as fit_command
from kornia_tpose.training.data.folder import write_folder
from kornia_tpose.training.fitting.fit import FitConfig, fit_frames

FAST = ["--body", "synthetic", "--steps", "2", "--size", "16"]
PREVIOUS = {"parameters.npz": b"previous parameters", "fit.json": b'{"previous": true}\n',
            "loss_curves.png": b"previous curves", "notes/mine.txt": b"the user's notes"}


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("KORNIA_TPOSE_CACHE", str(tmp_path / "cache"))


@pytest.fixture
def data(tiny_benchmark, tmp_path):
    d = tiny_benchmark
    idx = d.indices("test")[:3]
    return write_folder(tmp_path / "data", d.images[idx], d.keypoints[idx], d.confidence[idx],
                        d.groups()[idx], d.frame[idx], d.joints3d[idx])


@pytest.fixture
def previous(tmp_path):
    """An output folder of an earlier run."""
    out = tmp_path / "out"
    for name, content in PREVIOUS.items():
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        (out / name).write_bytes(content)
    return out


def _snapshot(path):
    return {p.relative_to(path).as_posix(): p.read_bytes()
            for p in sorted(path.rglob("*")) if p.is_file()}


def _leftovers(folder):
    """Temporary or moved-aside folders left next to the outputs."""
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def _run(argv, capsys):
    """``(exit status, stderr)`` of ``kornia-tpose argv`` (argparse errors included)."""
    capsys.readouterr()
    try:
        status = cli.main(argv)
    except SystemExit as exit_:
        status = exit_.code
    return status, capsys.readouterr().err


def _one_line(err):
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture
def no_fit(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("the fit must not start")

    monkeypatch.setattr(fit_command, "fit_frames", refuse)


CUDA = torch.cuda.is_available()


@pytest.mark.parametrize("options, argument, came", [
    (["--steps", "0"], "--steps", "'0'"),
    (["--steps", "-3"], "--steps", "'-3'"),
    (["--steps", "abc"], "--steps", "'abc'"),
    (["--steps", "1.5"], "--steps", "'1.5'"),
    (["--size", "0"], "--size", "'0'"),
    (["--size", "7"], "--size", "'7'"),
    (["--size", "100000"], "--size", "'100000'"),
    (["--texture-weight", "nan"], "--texture-weight", "'nan'"),
    (["--texture-weight", "inf"], "--texture-weight", "'inf'"),
    (["--texture-weight", "-1"], "--texture-weight", "'-1'"),
    (["--texture-weight", "heavy"], "--texture-weight", "'heavy'"),
    (["--threads", "0"], "--threads", "'0'"),
    (["--threads", "-2"], "--threads", "'-2'"),
    (["--device", "bogus"], "--device", "'bogus'"),
    (["--device", "meta"], "--device", "'meta'"),
    (["--device", "cuda:99"], "--device", "'cuda:99'"),
    pytest.param(["--device", "cuda"], "--device", "CUDA is not available",
                 marks=pytest.mark.skipif(CUDA, reason="CUDA is available here")),
])
def test_option_errors(data, previous, capsys, no_fit, options, argument, came):
    before = _snapshot(previous)
    status, err = _run(["fit", str(data), "--out", str(previous), "--overwrite", *FAST,
                        *options], capsys)
    assert status == 2
    line = _one_line(err)
    assert line.startswith("kornia-tpose fit: error: ") and argument in line
    assert "expected" in line and came in line
    assert _snapshot(previous) == before


@pytest.mark.parametrize("options, argument", [
    (["--threads", "0"], "--threads"), (["--device", "bogus"], "--device"),
])
def test_demo_shares_the_option_checks(tmp_path, capsys, options, argument):
    status, err = _run(["demo", "--quick", "--out", str(tmp_path / "demo"), *options], capsys)
    assert status == 2 and argument in _one_line(err)
    assert not (tmp_path / "demo").exists()


@pytest.mark.parametrize("name, expected", [
    ("cpu", "cpu"), ("cpu:0", "cpu"), (None, "cuda" if CUDA else "cpu"),
])
def test_parse_device(name, expected):
    assert fit_command.parse_device(name).type == expected


@pytest.mark.parametrize("name, expected", [
    ("bogus", "expected a torch device"), ("", "expected a torch device"),
    ("meta", "expected cpu, cuda, cuda:N or mps"), ("cuda:99", "expected an available device"),
])
def test_parse_device_refuses(name, expected):
    with pytest.raises(ValueError, match=f"--device: {expected}"):
        fit_command.parse_device(name)


def test_existing_output_is_kept_without_overwrite(data, previous, capsys, no_fit):
    before = _snapshot(previous)
    status, err = _run(["fit", str(data), "--out", str(previous), *FAST], capsys)
    assert status == 2
    line = _one_line(err)
    assert "--out: expected a new or empty folder" in line and str(previous) in line
    assert "--overwrite" in line
    assert _snapshot(previous) == before


@pytest.mark.parametrize("kind", ["file", "broken link"])
def test_output_that_is_not_a_folder(data, tmp_path, capsys, no_fit, kind):
    out = tmp_path / "out"
    if kind == "file":
        out.write_bytes(b"a file of the user")
    else:
        out.symlink_to(tmp_path / "nowhere")
    status, err = _run(["fit", str(data), "--out", str(out), "--overwrite", *FAST], capsys)
    assert status == 2
    assert f"--out: expected a folder, got {out}, which is a {kind}" in _one_line(err)
    assert out.is_symlink() if kind != "file" else out.read_bytes() == b"a file of the user"


@pytest.mark.parametrize("where", ["data", "parent", "images"])
def test_output_holding_the_data_is_refused(data, capsys, no_fit, where):
    out = {"data": data, "parent": data.parent, "images": data / "images"}[where]
    before = _snapshot(data)
    status, err = _run(["fit", str(data), "--out", str(out), "--overwrite", *FAST], capsys)
    assert status == 2
    line = _one_line(err)
    assert "--out: expected a folder that does not hold the data" in line
    assert _snapshot(data) == before


def test_a_new_output_folder(data, tmp_path, capsys):
    out = tmp_path / "a" / "b" / "out"
    status, err = _run(["fit", str(data), "--out", str(out), *FAST], capsys)
    assert status == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["fit.json", "loss_curves.png",
                                                     "parameters.npz"]
    assert _leftovers(out.parent) == []

    def refuse(literal):
        raise AssertionError(f"fit.json holds {literal}")

    summary = json.loads((out / "fit.json").read_text(), parse_constant=refuse)
    assert summary["images"] == 3 and summary["device"] == "cpu"
    assert all(math.isfinite(v) for v in summary["final"].values())
    assert math.isfinite(summary["pa_mpjpe"])
    with np.load(out / "parameters.npz", allow_pickle=False) as params:
        assert params["betas"].shape == (3, 10) and np.isfinite(params["rot6d"]).all()
        assert params["images"][0].startswith("images/")


def test_an_empty_output_folder_is_used(data, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    status, err = _run(["fit", str(data), "--out", str(out), *FAST], capsys)
    assert status == 0, err
    assert (out / "fit.json").is_file() and _leftovers(tmp_path) == []


def test_overwrite_replaces_the_folder_once_the_new_one_is_complete(data, previous, capsys,
                                                                    monkeypatch):
    before = _snapshot(previous)
    seen = []

    def spy(*args, **kwargs):
        seen.append(_snapshot(previous) == before)  # untouched while fitting
        return fit_frames(*args, **kwargs)

    monkeypatch.setattr(fit_command, "fit_frames", spy)
    status, err = _run(["fit", str(data), "--out", str(previous), "--overwrite", *FAST],
                       capsys)
    assert status == 0, err
    assert seen == [True]
    assert sorted(_snapshot(previous)) == ["fit.json", "loss_curves.png", "parameters.npz"]
    assert (previous / "fit.json").read_bytes() != before["fit.json"]
    assert _leftovers(previous.parent) == []


@pytest.mark.parametrize("overwrite", [False, True])
def test_a_fit_that_goes_non_finite_writes_nothing(data, tmp_path, capsys, overwrite):
    # a keypoint far off the image passes the folder checks; its squared residual
    # overflows float32 at the first step
    index = data / "annotations.json"
    entries = json.loads(index.read_text())
    entries[1]["keypoints"][3][0] = 1e30
    index.write_text(json.dumps(entries))
    out = tmp_path / "out"
    if overwrite:
        out.mkdir()
        (out / "fit.json").write_bytes(b"previous")
    before = _snapshot(tmp_path / "out") if overwrite else None
    status, err = _run(["fit", str(data), "--out", str(out), *FAST]
                       + (["--overwrite"] if overwrite else []), capsys)
    assert status == 2
    line = _one_line(err)
    assert "the fit went non-finite at step 0" in line and "nothing was written" in line
    assert f"entry 1 ({entries[1]['image']})" in line and "entry 0" not in line
    assert (_snapshot(out) == before) if overwrite else not out.exists()
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("field", ["betas", "camera", "history"])
def test_non_finite_results_are_not_written(data, previous, capsys, monkeypatch, field):
    # whatever the fit returns: its parameters and history are checked before writing
    def poisoned(*args, **kwargs):
        result = fit_frames(*args, **kwargs)
        if field == "history":
            result.history["keypoints"][-1] = math.nan
            return result
        value = getattr(result, field).clone()
        value[2, 0] = math.inf
        return replace(result, **{field: value})

    monkeypatch.setattr(fit_command, "fit_frames", poisoned)
    before = _snapshot(previous)
    status, err = _run(["fit", str(data), "--out", str(previous), "--overwrite", *FAST],
                       capsys)
    assert status == 2
    line = _one_line(err)
    assert "non-finite" in line
    assert ("the loss term keypoints" in line) if field == "history" else ("entry 2" in line)
    assert _snapshot(previous) == before and _leftovers(previous.parent) == []


def test_fit_frames_stops_at_the_first_non_finite_step(tiny_benchmark,
                                                       synthetic_body_and_layout):
    body, _ = synthetic_body_and_layout
    d = tiny_benchmark
    idx = d.indices("test")[:3]
    kp = d.keypoints[idx].clone()
    kp[1, 5] = math.nan  # the reproducer of the issue: one NaN keypoint
    steps = []
    # The keypoint loss's value check refuses it before any step ...
    with pytest.raises(ValueCheckError, match=r"keypoints: expected finite values"):
        fit_frames(body, d.images[idx], kp, d.confidence[idx], d.groups()[idx],
                   list(range(24)), config=FitConfig(steps=3),
                   progress=lambda step, terms: steps.append(step))
    assert steps == []
    # ... and without the value checks the fit stops at the first non-finite step.
    with value_checks(False), pytest.raises(
            FloatingPointError, match=r"at step 0: parameters of frames \[1\]") as e:
        fit_frames(body, d.images[idx], kp, d.confidence[idx], d.groups()[idx],
                   list(range(24)), config=FitConfig(steps=3),
                   progress=lambda step, terms: steps.append(step))
    assert e.value.frames == [1] and e.value.step == 0 and steps == []


@pytest.mark.parametrize("defect, expected", [
    (lambda e: e[1].update(group=0.7), "entry 1: field 'group': expected an integer, got 0.7"),
    (lambda e: e[2]["keypoints"][4].__setitem__(0, math.nan),
     "entry 2: field 'keypoints': row 4: expected finite u, v"),
    (lambda e: e[0]["keypoints"][0].__setitem__(2, -1.0),
     "entry 0: field 'keypoints': row 0: expected a confidence c that is finite and >= 0"),
    (lambda e: e[1]["keypoints"].pop(), "expected 24 rows of keypoints [[u, v, c], ...] "
     "(one per joint of the body, which has 24), got 23 rows"),
    (lambda e: e[1].update(image="../outside.png"), "entry 1: field 'image': expected a path "
     "inside the folder"),
    (lambda e: e[2].pop("joints3d"), "field 'joints3d': expected in every entry or in none"),
    (lambda e: e[0].update(keypoints="none"), "entry 0: field 'keypoints': expected a list"),
])
def test_bad_data_folders_are_refused_before_the_fit(data, previous, capsys, no_fit, defect,
                                                     expected):
    index = data / "annotations.json"
    entries = json.loads(index.read_text())
    defect(entries)
    index.write_text(json.dumps(entries))
    (data.parent / "outside.png").write_bytes((data / entries[0]["image"]).read_bytes())
    before = _snapshot(previous)
    status, err = _run(["fit", str(data), "--out", str(previous), "--overwrite", *FAST],
                       capsys)
    assert status == 2
    line = _one_line(err)
    assert f"{index}: " in line and expected in line
    assert _snapshot(previous) == before


def test_invalid_annotation_bytes_via_the_cli(data, previous, capsys, no_fit):
    index = data / "annotations.json"
    index.write_bytes(index.read_bytes()[:-5] + b"\xff]")
    before = _snapshot(previous)
    status, err = _run(["fit", str(data), "--out", str(previous), "--overwrite", *FAST],
                       capsys)
    assert status == 2 and f"{index}: expected UTF-8 text" in _one_line(err)
    assert _snapshot(previous) == before


@pytest.mark.parametrize("stage", ["writing", "renaming"])
def test_a_failure_while_writing_keeps_the_previous_outputs(data, previous, capsys,
                                                            monkeypatch, stage):
    before = _snapshot(previous)
    if stage == "writing":
        def full(fd):
            raise OSError(28, "No space left on device")

        monkeypatch.setattr(fit_command.os, "fsync", full)
    else:
        rename = fit_command.os.rename
        calls = []

        def flaky(src, dst):
            calls.append((src, dst))
            if len(calls) == 2:  # the new folder into place, after the old one moved aside
                raise OSError(5, "Input/output error")
            rename(src, dst)

        monkeypatch.setattr(fit_command.os, "rename", flaky)
    status, err = _run(["fit", str(data), "--out", str(previous), "--overwrite", *FAST],
                       capsys)
    assert status == 2 and _one_line(err).startswith("kornia-tpose fit: error: ")
    assert _snapshot(previous) == before and _leftovers(previous.parent) == []


def test_the_fit_runs_on_the_device(data, tmp_path, capsys, monkeypatch, device):
    seen = {}

    def spy(body, images, keypoints, confidence, group, joints, *, mapper, **kwargs):
        seen.update(images=images.device, keypoints=keypoints.device, group=group.device,
                    body=next(iter(body.buffers())).device,
                    mapper=next(iter(mapper.buffers())).device)
        return fit_frames(body, images, keypoints, confidence, group, joints, mapper=mapper,
                          **kwargs)

    monkeypatch.setattr(fit_command, "fit_frames", spy)
    out = tmp_path / "out"
    status, err = _run(["fit", str(data), "--out", str(out), "--device", str(device), *FAST],
                       capsys)
    assert status == 0, err
    assert {d.type for d in seen.values()} == {device.type}
    assert json.loads((out / "fit.json").read_text())["device"].startswith(device.type)
