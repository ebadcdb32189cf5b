"""``kornia-tpose fit``: clear one-line errors (exit 2) and outputs that are never lost."""

import json
import math
import os
import shutil
import subprocess
from dataclasses import replace

import numpy as np
import pytest
import torch

from kornia_tpose import cli
from kornia_tpose.core.check import ValueCheckError, value_checks
from kornia_tpose.training.commands import fit as fit_command
from kornia_tpose.training.commands import output
from kornia_tpose.training.fitting.fit import FitConfig, fit_frames
from tests.cli_run import interrupt_when_marked, run_cli

FAST = ["--body", "synthetic", "--steps", "2", "--size", "16"]
PREVIOUS = {"parameters.npz": b"previous parameters", "fit.json": b'{"previous": true}\n',
            "loss_curves.png": b"previous curves"}


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("KORNIA_TPOSE_CACHE", str(tmp_path / "cache"))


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
    status, _, err = run_cli(argv, capsys)
    return status, err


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


@pytest.mark.parametrize("here", [False, True])
def test_overwrite_never_deletes_what_fit_did_not_write(data, previous, capsys, monkeypatch,
                                                        here):
    """``--overwrite`` replaces an earlier fit's outputs only: a folder that also holds
    other files (the user's, a subfolder) is refused and left as it was, ``--out .``
    included."""
    (previous / "chapter1.tex").write_text("chapter 1")
    (previous / "figs").mkdir()
    (previous / "figs" / "f.png").write_bytes(b"figure")
    before = _snapshot(previous)
    if here:
        monkeypatch.chdir(previous)
    target = "." if here else str(previous)
    status, err = _run(["fit", str(data), "--out", target, "--overwrite", *FAST], capsys)
    assert status == 2
    line = _one_line(err)
    assert line.startswith("kornia-tpose fit: error: --out: --overwrite replaces only the "
                           "outputs of an earlier kornia-tpose fit (parameters.npz, fit.json, "
                           f"loss_curves.png), got {target}, which also holds chapter1.tex, "
                           "figs/")
    assert _snapshot(previous) == before
    assert _leftovers(previous.parent) == []


def test_a_keypoint_far_off_its_image_is_refused_naming_the_entry(data, tmp_path, capsys):
    # 1000 pixels off a 32-pixel image: the fit chased it (and at 1e30 it overflowed)
    index = data / "annotations.json"
    entries = json.loads(index.read_text())
    entries[1]["keypoints"][3][0] = 1000.0
    index.write_text(json.dumps(entries))
    out = tmp_path / "out"
    status, err = _run(["fit", str(data), "--out", str(out), *FAST], capsys)
    assert status == 2 and not out.exists()
    line = _one_line(err)
    assert f"entry 1: field 'keypoints': row 3: expected a keypoint within 1.5 image sizes " \
           f"of the image ({entries[1]['image']}" in line and "got (1000," in line


@pytest.mark.parametrize("overwrite", [False, True])
def test_a_fit_that_goes_non_finite_writes_nothing(data, tmp_path, capsys, overwrite,
                                                   monkeypatch):
    # a keypoint far off the image, past the reader's and the fit's checks (both
    # bypassed here to reach the fit's own guard): its squared residual overflows
    # float32 at the first step
    from kornia_tpose.training.data import folder
    from kornia_tpose.training.fitting import fit

    monkeypatch.setattr(folder, "NORMALIZED_KEYPOINT_BOUND", math.inf)
    monkeypatch.setattr(fit, "check_normalized_keypoints", lambda *args: None)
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
    (lambda e: e[1].update(group=0.7),
     "entry 1: field 'group': expected an integer or a clip name, got 0.7"),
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


# ------------------------------------------------------------ inputs inside --out
def _models(folder, synthetic_paths):
    """A user's models folder: an SMPL model and its UV layout (synthetic ones)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "SMPL_NEUTRAL.pkl").write_bytes(synthetic_paths.pkl.read_bytes())
    (folder / "uv.obj").write_bytes(synthetic_paths.obj.read_bytes())
    return folder


@pytest.mark.parametrize("where, named", [
    ("models", "--smpl-path"),  # the reproducer: --out is the models folder
    ("above", "--smpl-path"),
    ("uv only", "--uv-obj"),
    ("through a link", "--smpl-path"),
    ("linked out", "--smpl-path"),
])
def test_output_holding_the_model_files_is_refused(data, tmp_path, capsys, no_fit,
                                                   synthetic_paths, where, named):
    models = _models(tmp_path / "proj" / "models", synthetic_paths)
    (models / "fit.json").write_bytes(b"an earlier fit")
    smpl, uv = models / "SMPL_NEUTRAL.pkl", models / "uv.obj"
    out = models
    if where == "above":
        out = tmp_path / "proj"
    elif where == "uv only":
        smpl = synthetic_paths.pkl
    elif where == "through a link":  # --smpl-path names the model through a link
        (tmp_path / "link").symlink_to(models)
        smpl, uv = tmp_path / "link" / "SMPL_NEUTRAL.pkl", synthetic_paths.obj
    elif where == "linked out":  # --out reaches the models folder through a link
        (tmp_path / "via").symlink_to(tmp_path / "proj")
        out = tmp_path / "via" / "models"
    before = _snapshot(tmp_path / "proj")
    status, err = _run(["fit", str(data), "--out", str(out), "--overwrite", "--body", "smpl",
                        "--smpl-path", str(smpl), "--uv-obj", str(uv), "--steps", "2",
                        "--size", "16"], capsys)
    assert status == 2
    line = _one_line(err)
    assert "--out: expected a folder that does not hold the inputs of the run" in line
    assert f"the {named} file" in line
    assert _snapshot(tmp_path / "proj") == before
    assert _leftovers(out.parent) == []


@pytest.mark.parametrize("where", ["the cache", "above the cache"])
def test_output_holding_the_cache_is_refused(data, tmp_path, capsys, no_fit, monkeypatch,
                                             where):
    cache = tmp_path / "proj" / "cache"
    (cache / "synthetic_model").mkdir(parents=True)
    (cache / "anny_0.6.2_f1.npz").write_bytes(b"a converted Anny file")
    monkeypatch.setenv("KORNIA_TPOSE_CACHE", str(cache))
    out = cache if where == "the cache" else cache.parent
    before = _snapshot(tmp_path / "proj")
    status, err = _run(["fit", str(data), "--out", str(out), "--overwrite", *FAST], capsys)
    assert status == 2
    line = _one_line(err)
    assert "--out: expected a folder that does not hold the inputs of the run" in line
    assert f"the cache folder ($KORNIA_TPOSE_CACHE) {cache}" in line
    assert _snapshot(tmp_path / "proj") == before


@pytest.mark.parametrize("option", ["--smpl-path", "--uv-obj"])
@pytest.mark.parametrize("kind", ["missing", "folder"])
def test_a_missing_model_file_names_its_option(data, tmp_path, capsys, no_fit,
                                               synthetic_paths, option, kind):
    wrong = tmp_path / "nowhere"
    if kind == "folder":
        wrong.mkdir()
    files = {"--smpl-path": str(synthetic_paths.pkl), "--uv-obj": str(synthetic_paths.obj)}
    files[option] = str(wrong)
    status, err = _run(["fit", str(data), "--out", str(tmp_path / "out"), "--body", "smpl",
                        "--smpl-path", files["--smpl-path"], "--uv-obj", files["--uv-obj"],
                        "--steps", "2", "--size", "16"], capsys)
    assert status == 2
    line = _one_line(err)
    expected = "which is a folder" if kind == "folder" else "which does not exist"
    assert line.startswith(f"kornia-tpose fit: error: {option}: expected ")
    assert str(wrong) in line and expected in line
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------ an unwritable --out
@pytest.fixture
def read_only(tmp_path):
    """Make a folder read-only, for root too (``chattr +i``); undone afterwards."""
    made = []

    def make(folder):
        if os.geteuid() != 0:
            folder.chmod(0o555)
        elif shutil.which("chattr") is None or subprocess.run(
                ["chattr", "+i", str(folder)], capture_output=True).returncode != 0:
            pytest.skip("no way to make a folder read-only for root here")
        made.append(folder)
        return folder

    yield make
    for folder in made:
        if os.geteuid() == 0:
            subprocess.run(["chattr", "-i", str(folder)], capture_output=True)
        else:
            folder.chmod(0o755)


@pytest.mark.parametrize("depth", ["parent", "ancestor"])
def test_an_unwritable_output_folder_is_refused_before_the_fit(data, tmp_path, capsys,
                                                               no_fit, read_only, depth):
    parent = tmp_path / "locked"
    parent.mkdir()
    read_only(parent)
    out = parent / "out" if depth == "parent" else parent / "a" / "b" / "out"
    status, err = _run(["fit", str(data), "--out", str(out), *FAST], capsys)
    assert status == 2
    line = _one_line(err)
    assert line.startswith("kornia-tpose fit: error: --out: expected a folder that can be "
                           f"written, got {out}")
    assert str(parent) in line
    assert list(parent.iterdir()) == []


def test_an_old_folder_that_resists_deletion_is_named_and_the_run_succeeds(
        data, previous, capsys, monkeypatch):
    removed = []

    def stubborn(path):
        removed.append(path)
        raise PermissionError(13, "Permission denied", str(path / "fit.json"))

    monkeypatch.setattr(output, "_remove", stubborn)
    before = _snapshot(previous)
    status, err = _run(["fit", str(data), "--out", str(previous), "--overwrite", *FAST],
                       capsys)
    assert status == 0, err
    line = _one_line(err)
    (old,) = removed
    assert line.startswith(f"kornia-tpose fit: note: the outputs are written to {previous}")
    assert str(old) in line and "Permission denied" in line and "by hand" in line
    # moved aside inside the output folder, which stays the same folder
    assert old.parent == previous and _leftovers(previous) == [old.name]
    assert sorted(p.name for p in previous.iterdir() if p != old) == [
        "fit.json", "loss_curves.png", "parameters.npz"]
    assert _snapshot(old) == before  # the previous outputs, where the note says
    assert _leftovers(previous.parent) == []


# ------------------------------------------------------------ a damaged Anny cache
def _damaged_anny_cache(folder):
    from kornia_tpose.body.anny.convert import _installed_anny_version, converted_path

    path = converted_path(_installed_anny_version() or "0.6.2", folder)
    path.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    np.savez_compressed(path, v_template=rng.normal(size=(4000, 3)),
                        format_version=np.array(1))
    path.write_bytes(path.read_bytes()[:5000])  # truncated, like `head -c`
    return path


def test_a_damaged_anny_cache_is_named(data, tmp_path, capsys, no_fit):
    path = _damaged_anny_cache(tmp_path / "cache")
    status, err = _run(["fit", str(data), "--out", str(tmp_path / "out"), "--body", "anny",
                        "--steps", "2", "--size", "16"], capsys)
    assert status == 2
    line = _one_line(err)
    assert f"{path} is a damaged converted Anny file" in line
    assert line.endswith("delete it to convert again")
    assert not (tmp_path / "out").exists()


def test_auto_falls_back_to_the_synthetic_body_on_a_damaged_anny_cache(data, tmp_path,
                                                                      capsys):
    path = _damaged_anny_cache(tmp_path / "cache")
    out = tmp_path / "out"
    capsys.readouterr()
    status = cli.main(["fit", str(data), "--out", str(out), "--steps", "2", "--size", "16"])
    stdout, err = capsys.readouterr()
    assert status == 0, err
    assert "Traceback" not in err
    (note,) = [ln for ln in err.splitlines() if ln.startswith("note: ")]
    assert "the Anny body is not usable here" in note and str(path) in note
    assert note.endswith("using the synthetic body")
    assert json.loads(stdout)["body"] == "synthetic SMPL-layout body"  # stdout: the JSON
    assert json.loads((out / "fit.json").read_text())["body"] == "synthetic SMPL-layout body"


# ------------------------------------------------------------ Ctrl-C and SIGTERM
#: The child: ``kornia-tpose fit`` stopped at ``stage`` (the fit, or the writing of the
#: outputs into the temporary folder) until a signal comes; it marks the moment with a
#: file. SIGINT is made Python's own even where the test runs with Ctrl-C ignored.
_STOPPED_FIT = r"""
import os, signal, sys, time
signal.signal(signal.SIGINT, signal.default_int_handler)
from kornia_tpose import cli
from kornia_tpose.training.commands import fit

stage, marker = sys.argv[1], sys.argv[2]

def stop(*args, **kwargs):
    open(marker, "w").close()
    time.sleep(120)
    raise AssertionError("no signal came")

if stage == "fitting":
    fit.fit_frames = stop
else:
    fit.os.fsync = stop
sys.exit(cli.main(sys.argv[3:]))
"""


@pytest.mark.parametrize("signum, stage, overwrite", [
    ("SIGTERM", "writing", True), ("SIGINT", "fitting", False),
])
def test_an_interruption_writes_nothing(data, previous, tmp_path, signum, stage, overwrite):
    out = previous if overwrite else tmp_path / "new"
    before = _snapshot(previous)
    marker = tmp_path / "stopped"
    argv = ["fit", str(data), "--out", str(out), *FAST] + (["--overwrite"] if overwrite else [])
    returncode, stdout, err = interrupt_when_marked(_STOPPED_FIT, [stage, str(marker), *argv],
                                                    marker, signum)
    word, status = {"SIGTERM": ("terminated", 143), "SIGINT": ("interrupted", 130)}[signum]
    assert returncode == status, err
    assert _one_line(err) == f"kornia-tpose fit: {word}; nothing written"
    assert stdout == ""
    assert _snapshot(previous) == before
    assert not (tmp_path / "new").exists()
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("where", ["images", "data"])
def test_an_output_inside_the_data_folder_is_refused(data, capsys, no_fit, where):
    out = (data / "images" / "o") if where == "images" else (data / "o")
    before = _snapshot(data)
    status, err = _run(["fit", str(data), "--out", str(out), *FAST], capsys)
    assert status == 2
    assert _one_line(err) == (f"kornia-tpose fit: error: --out: expected a folder outside the "
                              f"data folder, got {out}, which is inside the data folder "
                              f"{data}; choose an --out outside it")
    assert _snapshot(data) == before and not out.exists()


def _stub_fit(body, images, *args, **kwargs):
    """A fit that returns at once: the identity pose, zero betas, a unit camera."""
    from kornia_tpose.geometry.rotations import rotmat_to_rot6d
    from kornia_tpose.training.fitting.fit import FitResult

    count = images.shape[0]
    eye = torch.eye(3).expand(count, body.num_joints, 3, 3)
    return FitResult(rot6d=rotmat_to_rot6d(eye), betas=torch.zeros(count, body.num_betas),
                     camera=torch.tensor([[1.0, 0.0, 0.0]]).expand(count, 3).clone(),
                     history={"total": [1.0, 0.5]})


@pytest.mark.parametrize("start", ["missing", "empty"])
def test_a_run_that_wrote_the_same_out_meanwhile_keeps_its_outputs(data, tmp_path, capsys,
                                                                   monkeypatch, start):
    # fit ... --out X & fit ... --out X: both found X new (or empty) at the start; the
    # other one finished first, while this one was fitting
    out = tmp_path / "out"
    if start == "empty":
        out.mkdir()
    monkeypatch.setattr(fit_command, "fit_frames", _stub_fit)
    write_outputs = output.write_outputs

    def other_run_first(folder, files, **kwargs):
        assert write_outputs(folder, PREVIOUS, overwrite=False) is None
        return write_outputs(folder, files, **kwargs)

    monkeypatch.setattr(fit_command, "write_outputs", other_run_first)
    status, err = _run(["fit", str(data), "--out", str(out), *FAST], capsys)
    assert status == 2
    line = _one_line(err)
    assert line.startswith(f"kornia-tpose fit: error: --out: expected a new or empty folder, "
                           f"got {out}, which was new or empty when the run started")
    assert _snapshot(out) == PREVIOUS and _leftovers(tmp_path) == []


def test_with_overwrite_the_other_runs_outputs_are_rechecked_and_replaced(data, previous,
                                                                          capsys, monkeypatch):
    monkeypatch.setattr(fit_command, "fit_frames", _stub_fit)

    def user_file_meanwhile(folder, files, **kwargs):
        raise AssertionError("refused before writing")

    real_check = output.check_output
    calls = []

    def check_then_add(out, overwrite, own, command):
        calls.append(out)
        if len(calls) == 2:  # at write time: another command left a file there
            (out / "notes.txt").write_text("the user's")
        return real_check(out, overwrite, own, command)

    monkeypatch.setattr(fit_command, "check_output", check_then_add)
    monkeypatch.setattr(fit_command, "write_outputs", user_file_meanwhile)
    status, err = _run(["fit", str(data), "--out", str(previous), "--overwrite", *FAST], capsys)
    assert status == 2 and "also holds notes.txt" in _one_line(err)
    assert len(calls) == 2
    assert (previous / "notes.txt").read_text() == "the user's"
    assert {k: v for k, v in _snapshot(previous).items() if k != "notes.txt"} == PREVIOUS


@pytest.fixture
def fit_keywords(monkeypatch):
    """The keyword arguments of the command's last ``fit_frames`` call (which runs)."""
    seen = {}

    def spy(*args, **kwargs):
        seen.update(kwargs)
        return fit_frames(*args, **kwargs)

    monkeypatch.setattr(fit_command, "fit_frames", spy)
    return seen


@pytest.mark.parametrize("calibrated", [False, True])
def test_a_folder_of_multi_view_instants_is_fitted_with_the_multi_view_run(
        tiny_benchmark, tmp_path, capsys, fit_keywords, calibrated):
    """A folder whose groups are the views of instants gets mesh consistency across them
    (the multi-view run (b)) and, where it has them, the views' extrinsics (before, every
    folder was fitted with the monocular weights and no calibration)."""
    from kornia_tpose.training.commands.demo import MULTIVIEW_RUNS, RUNS
    from kornia_tpose.training.data.folder import write_folder

    d = tiny_benchmark
    idx = torch.arange(4)
    view = torch.tensor([0, 1, 0, 1])
    extrinsics = torch.eye(4).repeat(4, 1, 1)
    extrinsics[1, :3, :3] = torch.tensor([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])  # turned
    extrinsics[3, :3, :3] = extrinsics[1, :3, :3]
    folder = write_folder(tmp_path / "views", d.images[idx], d.keypoints[idx],
                          d.confidence[idx], torch.tensor([0, 0, 1, 1]), torch.zeros(4),
                          view=view, extrinsics=extrinsics if calibrated else None)
    seen = fit_keywords
    out = tmp_path / "out"
    status, err = _run(["fit", str(folder), "--out", str(out), *FAST], capsys)
    assert status == 0, err
    expected = MULTIVIEW_RUNS["b"][1]
    assert seen["config"].weights.mesh == expected.mesh > 0
    assert seen["config"].weights.texture == expected.texture != RUNS["b"][1].texture
    assert seen["config"].weights.silhouette == 0.0  # a data folder has no person masks
    if calibrated:
        torch.testing.assert_close(seen["extrinsics"], extrinsics, rtol=0, atol=1e-6)
    else:
        assert seen["extrinsics"] is None
    summary = json.loads((out / "fit.json").read_text())
    assert summary["multiview"] is True and summary["extrinsics"] is calibrated
    # a folder of clips keeps the monocular run
    clips = write_folder(tmp_path / "clips", d.images[idx], d.keypoints[idx],
                         d.confidence[idx], torch.tensor([0, 0, 1, 1]), torch.arange(4))
    status, err = _run(["fit", str(clips), "--out", str(tmp_path / "out2"), *FAST], capsys)
    assert status == 0, err
    assert seen["config"].weights.mesh == RUNS["b"][1].mesh and seen["extrinsics"] is None
    # clips and instants in one folder: the monocular run, and a note says so
    mixed = write_folder(tmp_path / "mixed", d.images[idx], d.keypoints[idx],
                         d.confidence[idx], torch.tensor([0, 0, 1, 1]), torch.tensor([0, 0, 0, 1]),
                         view=torch.tensor([0, 1, -1, -1]))
    status, err = _run(["fit", str(mixed), "--out", str(tmp_path / "out3"), *FAST], capsys)
    assert status == 0, err
    assert seen["config"].weights.mesh == RUNS["b"][1].mesh
    assert (f"kornia-tpose fit: note: 1 of the groups of {mixed} are multi-view instants and "
            "the others clips: the folder is fitted with the monocular run (b)" in err), err


def test_the_adversarial_weight_can_be_chosen(data, tmp_path, capsys, fit_keywords):
    """Exact keypoints of a pose unlike everyday ones (a T-pose) were fitted badly under
    the prior, with no option to lower it; ``fit.json`` now also lists the weights."""
    seen = fit_keywords
    out = tmp_path / "out"
    status, err = _run(["fit", str(data), "--out", str(out), *FAST, "--adversarial-weight",
                        "0"], capsys)
    assert status == 0, err
    assert seen["config"].weights.adversarial == 0.0
    summary = json.loads((out / "fit.json").read_text())
    assert "adversarial" not in summary["weights"] and summary["weights"]["keypoints"] == 1.0
    status, err = _run(["fit", str(data), "--out", str(tmp_path / "out2"), *FAST], capsys)
    assert status == 0, err
    assert json.loads((tmp_path / "out2" / "fit.json").read_text())["weights"][
        "adversarial"] == 0.01  # the demo's run (b)
    status, err = _run(["fit", str(data), "--out", str(tmp_path / "bad"), *FAST,
                        "--adversarial-weight", "-1"], capsys)
    assert status == 2 and "--adversarial-weight" in err
