import json

import pytest

from kornia_tpose import cli
from kornia_tpose.training.commands.demo import QUICK_WARNING
from kornia_tpose.training.data.folder import load_folder, write_folder


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("KORNIA_TPOSE_CACHE", str(tmp_path / "cache"))


def test_demo_smoke(tmp_path, capsys):
    out = tmp_path / "demo"
    assert cli.main(["demo", "--quick", "--steps", "3", "--seeds", "1", "--body", "synthetic",
                     "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "(a) 2D keypoints + GAN prior" in printed and "PA-MPJPE" in printed
    results = json.loads((out / "results.json").read_text())
    assert set(results["runs"]) == {"a", "b", "c"}
    assert all(len(r["pa_mpjpe"]) == 1 for r in results["runs"].values())
    assert "texture" in results["histories"]["0"]["b"]
    assert len(results["histories"]["0"]["a"]["total"]) == 3
    for name in ("loss_curves.png", "overlays.png", "texture_maps.png"):
        assert (out / name).stat().st_size > 0, name
    assert printed.count(QUICK_WARNING) == 2  # under both tables


def test_fit_on_a_data_folder(tiny_benchmark, tmp_path):
    d = tiny_benchmark
    idx = d.indices("test")[:3]
    folder = write_folder(tmp_path / "data", d.images[idx], d.keypoints[idx], d.confidence[idx],
                          d.groups()[idx], d.frame[idx], d.joints3d[idx])
    loaded = load_folder(folder, 32)
    assert loaded.images.shape == (3, 3, 32, 32) and loaded.joints3d.shape == (3, 24, 3)
    # PNG is 8-bit: images agree to quantisation, keypoints exactly (pixels and back)
    assert (loaded.images - d.images[idx]).abs().max() <= 0.5 / 255 + 1e-6
    assert (loaded.keypoints - d.keypoints[idx]).abs().max() < 1e-5
    out = tmp_path / "fit"
    assert cli.main(["fit", str(folder), "--steps", "2", "--size", "32", "--body", "synthetic",
                     "--out", str(out)]) == 0
    summary = json.loads((out / "fit.json").read_text())
    assert summary["images"] == 3 and "pa_mpjpe" in summary
    assert (out / "parameters.npz").exists()


def test_demo_on_a_data_folder(tiny_benchmark, tmp_path, capsys):
    d = tiny_benchmark
    idx = d.indices("test")[:3]
    folder = write_folder(tmp_path / "data", d.images[idx], d.keypoints[idx], d.confidence[idx],
                          d.groups()[idx], d.frame[idx], d.joints3d[idx])
    out = tmp_path / "demo"
    assert cli.main(["demo", "--quick", "--steps", "2", "--seeds", "1", "--body", "synthetic",
                     "--data", str(folder), "--out", str(out)]) == 0
    results = json.loads((out / "results.json").read_text())
    assert set(results["runs"]) == {"a", "b", "c"}
    assert "(c) 3D ground truth" in capsys.readouterr().out


def test_check_subcommand(tmp_path, capsys):
    target = tmp_path / "checks.json"
    status = cli.main(["check", "--only", "rotations_vs_scipy", "--cases", "2", "--json",
                       str(target)])
    assert status == 0
    assert "rotations_vs_scipy" in capsys.readouterr().out
    assert json.loads(target.read_text())["results"][0]["name"] == "rotations_vs_scipy"


def test_convert_smpl(synthetic_paths, tmp_path):
    dst = tmp_path / "model.npz"
    assert cli.main(["convert-smpl", str(synthetic_paths.pkl), str(dst)]) == 0
    from kornia_tpose.body.smpl import SMPL

    assert SMPL.from_file(dst).num_joints == 24


def test_errors(tmp_path, capsys):
    with pytest.raises(SystemExit):
        cli.main([])
    with pytest.raises(SystemExit):
        cli.main(["demo", "--body", "dragon"])
    assert cli.main(["demo", "--body", "smpl", "--out", str(tmp_path)]) == 2
    assert "--smpl-path" in capsys.readouterr().err
    assert cli.main(["fit", str(tmp_path), "--body", "synthetic"]) == 2
    assert "annotations.json" in capsys.readouterr().err


def test_the_table_warns_when_3d_supervision_is_not_better():
    from kornia_tpose.training.commands.demo import format_results

    def runs(c):
        return {"runs": {r: {"label": r, "mpjpe": [v], "pa_mpjpe": [v]}
                         for r, v in (("a", 50.0), ("b", 40.0), ("c", c))}}

    assert "warning" not in format_results(runs(5.0))
    assert "(c) 3D supervision is not better than (a)" in format_results(runs(60.0))
    assert format_results(runs(5.0), quick=True).endswith(QUICK_WARNING)


def _option_help(command: str, option: str) -> str:
    """The help text of ``option`` of ``kornia-tpose command``, as ``--help`` prints it."""
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    (action,) = [a for a in sub._actions if option in a.option_strings]
    return sub._get_formatter()._expand_help(action)


def test_the_help_says_what_the_options_do():
    """The help of the options whose text was wrong or silent about what they do."""
    seeds = _option_help("demo", "--seeds")
    assert "--data" in seeds and "once per seed" in seeds  # honoured with --data
    assert "ignored with --data" in _option_help("demo", "--protocol")
    # the synthetic benchmark's only; a folder or npz has its own groups
    assert "synthetic" in _option_help("train", "--grouping")
    assert "validations" in _option_help("train", "--checkpoint-every")  # val_check_interval
    assert "discriminator" in _option_help("train", "--lr")  # discriminator_lr=args.lr
    assert "--resume" in _option_help("train", "--out")  # or a new or empty folder
    assert "which of the regressor's estimates" in _option_help(
        "train", "--adversarial-iterations")
    assert "padded" in _option_help("fit", "--size")  # non-square images, never stretched
    assert "1" in _option_help("fit", "--texture-weight")  # RUNS["b"]'s texture weight
