"""The image-plane oracle of ``benchmarks.texture_signal`` (measurement 5) is the truth."""

import pytest
import torch

from benchmarks.texture_signal import (
    SurfaceMarkers,
    format_ceiling,
    oracle_targets,
    oracle_vertex_ids,
)
from kornia_tpose.geometry.camera import WeakPerspectiveCamera, normalized_to_pixels
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat


def test_markers_follow_the_joints(synthetic_body_and_layout):
    body, _ = synthetic_body_and_layout
    ids = torch.tensor([0, 5, int(body.faces.max())])
    pose = 0.2 * torch.randn(2, 24, 3, generator=torch.Generator().manual_seed(0))
    out, marked = body(pose=pose), SurfaceMarkers(body, ids)(pose=pose)
    assert torch.equal(marked.joints[:, :24], out.joints)
    assert torch.equal(marked.joints[:, 24:], out.vertices[:, ids])
    assert torch.equal(marked.vertices, out.vertices)
    assert SurfaceMarkers(body, ids).num_joints == body.num_joints  # delegated


def test_oracle_vertex_ids_spread_over_the_mesh():
    assert oracle_vertex_ids(6890).tolist() == list(range(0, 6890, 8))
    assert oracle_vertex_ids(500).tolist() == list(range(500))


def test_oracle_targets_are_where_the_benchmark_sees_the_truth(tiny_benchmark,
                                                               synthetic_body_and_layout):
    """The markers of the true pose, through the benchmark's camera, land on the
    benchmark's keypoints (written by the data generator, noise 0 here) for the joints
    and on the oracle's targets for the vertices: the oracle's loss is 0 at the truth."""
    body, _ = synthetic_body_and_layout
    d = tiny_benchmark
    rotmats, betas, camera = axis_angle_to_rotmat(d.pose), d.betas.float(), d.camera.float()
    ids = oracle_vertex_ids(int(body.faces.max()) + 1)
    targets = oracle_targets(body, ids, rotmats, betas, camera)
    marked = SurfaceMarkers(body, ids)(pose=rotmats, betas=betas, pose_type="rotmat")
    projected = WeakPerspectiveCamera.from_vector(camera).project(marked.joints)
    torch.testing.assert_close(projected[:, :24], d.keypoints, atol=1e-5, rtol=0)
    torch.testing.assert_close(projected[:, 24:], targets)
    # the targets spread over the person's image extent, in the image
    pixels = normalized_to_pixels(targets, tuple(d.images.shape[-2:]))
    assert ((pixels > -0.5) & (pixels < d.images.shape[-1] - 0.5)).all()
    spread = pixels.amax(1) - pixels.amin(1)
    assert (spread > 5).all()
    # another pose's targets are not these (the comparison can fail)
    other = oracle_targets(body, ids, rotmats.flip(0), betas.flip(0), camera)
    assert (other - targets).abs().amax() > 0.1


def test_format_ceiling_reports_the_share_of_the_gap():
    text = format_ceiling({"clip": [{"a": 100.0, "a + oracle": 75.0, "c": 0.0},
                                    {"a": 50.0, "a + oracle": 50.0, "c": 10.0}]})
    assert "a + oracle" in text and "75.0 (  25%)" in text and "50.0 (   0%)" in text


def test_the_oracle_reaches_the_training_module_as_keypoints(tiny_benchmark,
                                                             synthetic_body_and_layout):
    """benchmarks.training_ceiling's wiring: with the true parameters the module's keypoint
    term over joints + markers is 0, with the targets of another pose it is not; the
    regressor sees the 24 body keypoints only."""
    from benchmarks.training_ceiling import FirstKeypoints, with_oracle
    from kornia_tpose.geometry.rotations import rotmat_to_rot6d
    from kornia_tpose.losses.composite import LossWeights
    from kornia_tpose.training.data.dataset import collate_samples
    from kornia_tpose.training.lightning.module import TexturePoseConfig, TexturePoseModule
    from tests.training.oracle import Oracle

    body, _ = synthetic_body_and_layout
    d = tiny_benchmark
    index = d.indices("train")
    rotmats, betas = axis_angle_to_rotmat(d.pose[index]), d.betas[index].float()
    camera = d.camera[index].float()
    ids = oracle_vertex_ids(int(body.faces.max()) + 1)
    samples = d.samples(index, grouping="clip", labels="keypoints")

    def keypoint_term(targets):
        batch = collate_samples(with_oracle(samples, targets))
        module = TexturePoseModule(
            Oracle(rotmat_to_rot6d(rotmats), betas, camera), SurfaceMarkers(body, ids),
            config=TexturePoseConfig(weights=LossWeights(keypoints=1.0),
                                     keypoint_joints=list(range(24 + len(ids)))))
        return float(module.loss(batch)[0].terms["keypoints"])

    truth = oracle_targets(body, ids, rotmats, betas, camera)
    assert keypoint_term(truth) < 1e-10
    assert keypoint_term(truth.flip(0)) > 1e-3
    seen = []

    class Spy(torch.nn.Module):
        def forward(self, keypoints, confidence):
            seen.append((keypoints.shape, confidence.shape))
            return keypoints

    batch = collate_samples(with_oracle(samples, truth))
    FirstKeypoints(Spy(), 24)(batch.keypoints, batch.keypoint_confidence)
    assert seen == [((len(samples), 24, 2), (len(samples), 24))]
    with pytest.raises(ValueError, match="targets: expected one per sample"):
        with_oracle(samples, truth[:1])


def test_training_ceiling_runs(tmp_path):
    """The benchmark's smoke configuration writes its three rows, one value per seed."""
    import json

    from benchmarks.training_ceiling import main

    assert main(["--quick", "--body", "synthetic", "--seeds", "1", "--steps", "2",
                 "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "training_ceiling.json").read_text())
    assert list(report["pa_mpjpe"]) == ["a", "a + oracle", "c"]
    assert all(len(v) == 1 and v[0] > 0 for v in report["pa_mpjpe"].values())


def test_oracle_points_weigh_as_much_as_the_keypoints():
    from benchmarks.texture_signal import oracle_confidence

    confidence = torch.tensor([[1.0, 0.0, 0.5], [0.0, 0.0, 0.0]])
    weights = oracle_confidence(confidence, 4)
    assert weights.shape == (2, 4)
    torch.testing.assert_close(weights.sum(-1), confidence.sum(-1))
    assert torch.equal(weights[0], torch.full((4,), 0.375))


def test_lsp_like_joints_are_the_fourteen_annotated_ones():
    from benchmarks.texture_signal import LSP_LIKE_JOINTS
    from kornia_tpose.body.joints import LSP14_JOINT_NAMES, SMPL_JOINT_NAMES

    names = [SMPL_JOINT_NAMES[j] for j in LSP_LIKE_JOINTS]
    assert len(set(LSP_LIKE_JOINTS)) == 14
    # LSP's names, with SMPL's head joint standing for the head top
    assert names == [n if n != "head_top" else "head" for n in LSP14_JOINT_NAMES]


def test_diagnostic_options_refuse_counts_below_one(capsys):
    from benchmarks.common import diagnostic_parser

    parser = diagnostic_parser("doc", seeds=3, steps=100, steps_help="steps", out="o")
    args = parser.parse_args([])
    assert (args.seeds, args.steps, args.body, args.out, args.quick) == (3, 100, "auto", "o",
                                                                         False)
    for option in ("--seeds", "--steps"):
        with pytest.raises(SystemExit):
            parser.parse_args([option, "0"])
        assert f"argument {option}: expected an integer >= 1, got 0" in capsys.readouterr().err


def test_observed_confidence_keeps_only_the_observed_joints():
    from benchmarks.texture_signal import LSP_LIKE_JOINTS, observed_confidence

    confidence = torch.full((2, 24), 0.5)
    confidence[1, 7] = 0.0  # an already missing keypoint stays missing
    assert observed_confidence(confidence, None) is confidence
    kept = observed_confidence(confidence, LSP_LIKE_JOINTS)
    outside = [j for j in range(24) if j not in LSP_LIKE_JOINTS]
    assert (kept[:, outside] == 0).all()
    expected = confidence[:, list(LSP_LIKE_JOINTS)]
    assert torch.equal(kept[:, list(LSP_LIKE_JOINTS)], expected)


def test_silhouette_rows_add_the_term_to_each_base_at_each_weight():
    from dataclasses import replace

    from benchmarks.texture_signal import SILHOUETTE_WEIGHTS, silhouette_rows
    from kornia_tpose.training.commands.demo import MULTIVIEW_RUNS, RUNS

    clips, views = silhouette_rows("clip"), silhouette_rows("instant")
    # "texture" is the demo's (b) without its silhouette term; the demo's (b) is a row
    assert clips["texture"] == replace(RUNS["b"][1], silhouette=0.0)
    assert views["texture"] == replace(MULTIVIEW_RUNS["b"][1], silhouette=0.0)
    assert RUNS["b"][1] in clips.values() and MULTIVIEW_RUNS["b"][1] in views.values()
    assert views["mesh"].texture == 0.0 and views["mesh"].mesh == MULTIVIEW_RUNS["b"][1].mesh
    for weight in SILHOUETTE_WEIGHTS:
        row = clips[f"texture + silhouette {weight:g}"]
        assert row.silhouette == weight and row.texture == RUNS["b"][1].texture
        assert views[f"mesh + silhouette {weight:g}"].silhouette == weight
        assert clips[f"a + silhouette {weight:g}"] == replace(RUNS["a"][1], silhouette=weight)
    assert "mesh + silhouette 0.1" not in clips
    assert all(w.silhouette == 0 for n, w in clips.items() if "silhouette" not in n)


def test_texture_signal_runs_every_measurement(tmp_path, capsys):
    """The smoke configuration of measurements 1-6 writes every row, one value per seed."""
    import json

    from benchmarks.texture_signal import main, silhouette_rows

    assert main(["--quick", "--body", "synthetic", "--seeds", "1", "--steps", "2",
                 "--ceiling", "--silhouette", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "texture_signal.json").read_text())
    for grouping in ("clip", "instant"):
        assert list(report["silhouette"][grouping][0]) == list(silhouette_rows(grouping))
        assert "a + oracle" in report["ceiling"][grouping][0]
    assert "6. the silhouette term" in capsys.readouterr().out
