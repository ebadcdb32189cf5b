"""``kornia-tpose demo``: its output folder is handled as ``fit``'s (all or nothing)."""

import json

import pytest
import torch

from kornia_tpose.training.commands import demo as demo_command
from kornia_tpose.training.data.folder import write_folder
from tests.cli_run import interrupt_when_marked, run_cli

#: The smallest demo on a data folder (one step per run).
FAST = ["--quick", "--steps", "1", "--seeds", "1", "--body", "synthetic"]
PREVIOUS = {"results.json": b'{"previous": true}\n', "loss_curves.png": b"previous curves",
            "overlays.png": b"previous overlays", "texture_maps.png": b"previous maps"}


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("KORNIA_TPOSE_CACHE", str(tmp_path / "cache"))


def _write(tiny_benchmark, folder, joints3d=True):
    d = tiny_benchmark
    idx = d.indices("test")[:3]
    return write_folder(folder, d.images[idx], d.keypoints[idx], d.confidence[idx],
                        d.groups()[idx], d.frame[idx], d.joints3d[idx] if joints3d else None)


@pytest.fixture
def previous(tmp_path):
    """The output folder of an earlier demo."""
    out = tmp_path / "out"
    out.mkdir()
    for name, content in PREVIOUS.items():
        (out / name).write_bytes(content)
    return out


@pytest.fixture
def no_run(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("no run must start")

    monkeypatch.setattr(demo_command, "fit_frames", refuse)


def _snapshot(path):
    return {p.relative_to(path).as_posix(): p.read_bytes()
            for p in sorted(path.rglob("*")) if p.is_file()}


def _error(argv, capsys):
    status, _, err = run_cli(argv, capsys)
    assert status == 2, err
    lines = err.strip().splitlines()
    assert "Traceback" not in err
    assert lines[-1].startswith("kornia-tpose demo: error: "), err
    return lines[-1].removeprefix("kornia-tpose demo: error: ")


def _strict_json(text):
    def refuse(constant):
        raise ValueError(f"non-standard JSON constant {constant}")

    return json.loads(text, parse_constant=refuse)


def test_a_used_folder_is_kept_without_overwrite(data, previous, capsys, no_run):
    before = _snapshot(previous)
    message = _error(["demo", *FAST, "--data", str(data), "--out", str(previous)], capsys)
    assert message.startswith(f"--out: expected a new or empty folder, got {previous}, which "
                              "holds loss_curves.png, overlays.png, results.json, "
                              "texture_maps.png; pass --overwrite")
    assert _snapshot(previous) == before


def test_overwrite_never_deletes_what_the_demo_did_not_write(data, previous, capsys, no_run):
    (previous / "notes.txt").write_text("mine")
    before = _snapshot(previous)
    message = _error(["demo", *FAST, "--data", str(data), "--out", str(previous),
                      "--overwrite"], capsys)
    assert message.startswith("--out: --overwrite replaces only the outputs of an earlier "
                              "kornia-tpose demo (results.json, loss_curves.png, overlays.png, "
                              f"texture_maps.png), got {previous}, which also holds notes.txt")
    assert _snapshot(previous) == before


def test_overwrite_replaces_every_output_at_once(data, previous, capsys, monkeypatch):
    """The previous outputs stay as they were while the runs go on, and then all go:
    no stale pictures of an earlier synthetic demo next to a ``--data`` demo's results.
    A non-finite value is written as null (strict JSON)."""
    before = _snapshot(previous)
    seen = []
    fit_frames = demo_command.fit_frames

    def spy(*args, **kwargs):
        seen.append(_snapshot(previous) == before)
        fitted = fit_frames(*args, **kwargs)
        fitted.history["total"][0] = float("nan")
        return fitted

    monkeypatch.setattr(demo_command, "fit_frames", spy)
    status, _, err = run_cli(["demo", *FAST, "--data", str(data), "--out", str(previous),
                              "--overwrite"], capsys)
    assert status == 0, err
    assert seen == [True, True, True]  # runs (a), (b), (c)
    assert sorted(_snapshot(previous)) == ["loss_curves.png", "results.json"]
    results = _strict_json((previous / "results.json").read_text())
    assert set(results["runs"]) == {"a", "b", "c"}
    assert results["histories"]["0"]["a"]["total"][0] is None
    assert sorted(p.name for p in previous.parent.iterdir() if p.name.startswith(".")) == []


def test_an_early_failure_leaves_no_folder(tmp_path, capsys):
    out = tmp_path / "new" / "out"
    message = _error(["demo", *FAST, "--data", str(tmp_path / "none"), "--out", str(out)],
                     capsys)
    assert message.startswith("--data: expected a folder with an annotations.json")
    assert not (tmp_path / "new").exists()


def test_a_bad_model_file_names_its_option(synthetic_paths, tmp_path, capsys):
    bad = tmp_path / "model.pkl"
    bad.write_text("not a model\n")
    out = tmp_path / "out"
    message = _error(["demo", *FAST, "--body", "smpl", "--smpl-path", str(bad), "--uv-obj",
                      str(synthetic_paths.obj), "--out", str(out)], capsys)
    assert message.startswith("--smpl-path: "), message
    assert not out.exists()


def test_a_data_folder_without_3d_joints_gives_strict_json(tiny_benchmark, tmp_path,
                                                            capsys):
    """Runs (a) and (b) are fitted, not scored: null in results.json (never ``NaN``),
    n/a in the table."""
    folder = _write(tiny_benchmark, tmp_path / "no3d", joints3d=False)
    out = tmp_path / "out"
    status, printed, err = run_cli(["demo", *FAST, "--data", str(folder), "--out", str(out)],
                                   capsys)
    assert status == 0, err
    results = _strict_json((out / "results.json").read_text())
    assert set(results["runs"]) == {"a", "b"}
    for run in results["runs"].values():
        assert run["mpjpe"] == [None] and run["pa_mpjpe"] == [None]
    assert "nan" not in printed and printed.count("n/a (no 3D joints)") == 2


@pytest.mark.parametrize("joints3d", [False, True])
def test_a_data_folder_demo_says_what_runs(tiny_benchmark, tmp_path, capsys, monkeypatch,
                                           joints3d):
    """The runs printed are those fitted (no (c) without joints3d), ``--seeds`` times each,
    and no label names the silhouette term, which a data folder (no person masks) has
    not."""
    folder = _write(tiny_benchmark, tmp_path / "folder", joints3d=joints3d)
    out = tmp_path / "out"
    fitted = []
    fit_frames = demo_command.fit_frames

    def spy(*args, config, **kwargs):
        fitted.append(config.weights)
        return fit_frames(*args, config=config, **kwargs)

    monkeypatch.setattr(demo_command, "fit_frames", spy)
    status, printed, err = run_cli(["demo", *FAST, "--seeds", "2", "--data", str(folder),
                                    "--out", str(out)], capsys)
    assert status == 0, err
    runs = ("a", "b", "c") if joints3d else ("a", "b")
    assert len(fitted) == 2 * len(runs) and all(w.silhouette == 0 for w in fitted)
    (line,) = [x for x in printed.splitlines() if x.startswith("body: ")]
    assert f"runs {runs} on --data {folder}, 2 seed(s) each" in line, line
    results = json.loads((out / "results.json").read_text())
    assert tuple(results["runs"]) == runs
    labels = {run: r["label"] for run, r in results["runs"].items()}
    assert labels["b"] == "2D keypoints + GAN prior + texture (+ shape) consistency"
    for run, label in labels.items():
        assert f"({run}) {label}" in line and f"({run}) {label}" in printed
    assert "silhouette" not in printed.lower()


def test_a_data_folder_demo_fits_every_seed(tiny_benchmark, tmp_path, capsys, monkeypatch):
    """``--seeds N --data FOLDER``: every run fitted N times to the same frames, seed ``s``
    with the real poses of ``real_pose_pool(..., seed=s)`` and a generator seeded ``s``
    (as the synthetic ablation's seed ``s``); the table and results.json hold N scores
    per run, and seed 0 is the one fit of ``--seeds 1``."""
    folder = _write(tiny_benchmark, tmp_path / "folder", joints3d=True)
    calls, pools = [], {}
    fit_frames, real_pose_pool = demo_command.fit_frames, demo_command.real_pose_pool

    def pool(num_betas, size, seed, *args, **kwargs):
        real = real_pose_pool(num_betas, size, seed, *args, **kwargs)
        pools[id(real)] = seed
        return real

    def spy(*args, real, generator, **kwargs):
        calls.append((pools[id(real)], generator.initial_seed()))
        return fit_frames(*args, real=real, generator=generator, **kwargs)

    monkeypatch.setattr(demo_command, "real_pose_pool", pool)
    monkeypatch.setattr(demo_command, "fit_frames", spy)
    out3 = tmp_path / "three"
    status, printed, err = run_cli(["demo", *FAST, "--seeds", "3", "--data", str(folder),
                                    "--out", str(out3)], capsys)
    assert status == 0, err
    assert calls == [(s, s) for s in range(3) for _ in "abc"]
    three = _strict_json((out3 / "results.json").read_text())
    assert sorted(three["histories"]) == ["0", "1", "2"]
    for run in "abc":
        assert len(three["runs"][run]["pa_mpjpe"]) == 3
        assert len(three["runs"][run]["seconds"]) == 3
        assert sorted(three["histories"]["2"]) == ["a", "b", "c"]
    # the table shows the three scores of each run, as they are in results.json
    for run in "abc":
        label = three["runs"][run]["label"]
        (row,) = [x for x in printed.splitlines() if x.startswith(f"({run}) {label}  ")]
        scores = " ".join(f"{v:.1f}" for v in three["runs"][run]["pa_mpjpe"])
        assert row.rstrip().endswith(scores), row
    calls.clear()
    out1 = tmp_path / "one"
    status, _, err = run_cli(["demo", *FAST, "--seeds", "1", "--data", str(folder),
                              "--out", str(out1)], capsys)
    assert status == 0, err
    one = _strict_json((out1 / "results.json").read_text())
    for run in "abc":
        assert one["runs"][run]["pa_mpjpe"] == three["runs"][run]["pa_mpjpe"][:1]


#: The child: ``kornia-tpose demo`` stopped in its first multi-view run (the monocular
#: runs and their pictures done) until a signal comes; it marks the moment with a file.
#: SIGINT is made Python's own.
_STOPPED_DEMO = r"""
import signal, sys, time
signal.signal(signal.SIGINT, signal.default_int_handler)
from kornia_tpose import cli
from kornia_tpose.training.commands import demo

marker = sys.argv[1]
fit_frames, calls = demo.fit_frames, []

def stop(*args, **kwargs):
    calls.append(1)
    if len(calls) <= 3:  # the monocular runs (a), (b), (c)
        return fit_frames(*args, **kwargs)
    open(marker, "w").close()
    time.sleep(120)
    raise AssertionError("no signal came")

demo.fit_frames = stop
sys.exit(cli.main(sys.argv[2:]))
"""


@pytest.mark.parametrize("signum", ["SIGINT", "SIGTERM"])
def test_an_interruption_writes_nothing(previous, tmp_path, monkeypatch, signum):
    before = _snapshot(previous)
    marker, scratch = tmp_path / "stopped", tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setenv("TMPDIR", str(scratch))  # where the pictures are drawn
    argv = ["demo", *FAST, "--protocol", "both", "--out", str(previous), "--overwrite"]
    returncode, _, err = interrupt_when_marked(_STOPPED_DEMO, [str(marker), *argv], marker,
                                               signum)
    word, status = {"SIGTERM": ("terminated", 143), "SIGINT": ("interrupted", 130)}[signum]
    assert returncode == status, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].endswith(f"kornia-tpose demo: {word}; nothing written")
    assert _snapshot(previous) == before
    assert [p.name for p in scratch.iterdir() if p.name.startswith("kornia_tpose")] == []
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_an_output_inside_the_data_folder_is_refused(data, capsys, no_run):
    out = data / "images" / "x"
    before = _snapshot(data)
    message = _error(["demo", *FAST, "--data", str(data), "--out", str(out)], capsys)
    assert message == (f"--out: expected a folder outside the --data folder, got {out}, which "
                       f"is inside the --data folder {data}; choose an --out outside it")
    assert _snapshot(data) == before and not out.exists()


def test_a_data_folder_of_multi_view_instants_gets_the_multi_view_rows(tiny_benchmark,
                                                                        tmp_path, capsys,
                                                                        monkeypatch):
    """As ``kornia-tpose fit``: a folder whose groups are all instants is fitted with the
    multi-view rows (mesh consistency across the views) and the views' extrinsics
    (before, with the monocular rows and no calibration)."""
    d = tiny_benchmark
    idx = d.indices("test")[:4]
    extrinsics = torch.eye(4).repeat(4, 1, 1)
    extrinsics[1::2, :3, :3] = torch.tensor([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])
    folder = write_folder(tmp_path / "views", d.images[idx], d.keypoints[idx],
                          d.confidence[idx], torch.tensor([0, 0, 1, 1]), torch.zeros(4),
                          d.joints3d[idx], view=torch.tensor([0, 1, 0, 1]),
                          extrinsics=extrinsics)
    seen, fit_frames = [], demo_command.fit_frames

    def spy(*args, **kwargs):
        seen.append(kwargs)
        return fit_frames(*args, **kwargs)

    monkeypatch.setattr(demo_command, "fit_frames", spy)
    status, printed, err = run_cli(["demo", *FAST, "--data", str(folder),
                                    "--out", str(tmp_path / "out")], capsys)
    assert status == 0, err
    b = seen[1]["config"]
    assert b.weights.mesh == demo_command.MULTIVIEW_RUNS["b"][1].mesh > 0
    assert b.weights.silhouette == 0  # a data folder has no person masks
    assert b.texture_start == round(demo_command.MULTIVIEW_TEXTURE_START * 1)
    for kwargs in seen:
        torch.testing.assert_close(kwargs["extrinsics"], extrinsics, rtol=0, atol=1e-6)
    assert "mesh consistency across views" in printed
