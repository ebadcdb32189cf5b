"""A checkpoint records the body it was trained with; loading refuses another body.

Two bodies of the same sizes (another gender of SMPL, the synthetic SMPL for a real
one) fit the same regressor's tensors, so the weights alone cannot tell them apart:
the checkpoint's body identity (kind, sizes, a fingerprint of the model's values) does.
A float64 copy of the training's body, or the same model read from its file, is the
same body; a checkpoint written before the identity was recorded loads with a warning.
"""

import hashlib
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
import torch

pl = pytest.importorskip("pytorch_lightning")

from kornia_tpose.body.smpl import SMPL  # noqa: E402
from kornia_tpose.body.synthetic import (  # noqa: E402
    synthetic_smpl,
    synthetic_smpl_arrays,
    write_synthetic_model,
)
from kornia_tpose.cli import main  # noqa: E402
from kornia_tpose.losses.composite import LossWeights  # noqa: E402
from kornia_tpose.models import KeypointRegressor  # noqa: E402
from kornia_tpose.training.data.dataset import SampleListDataset, collate_samples  # noqa: E402
from kornia_tpose.training.data.loader import ResumableDataLoader  # noqa: E402
from kornia_tpose.training.data.sampler import GroupBatchSampler  # noqa: E402
from kornia_tpose.training.lightning.module import (  # noqa: E402
    TexturePoseConfig,
    TexturePoseModule,
)

CONFIG = TexturePoseConfig(weights=LossWeights(keypoints=1.0),
                           regressor_inputs=("keypoints", "keypoint_confidence"))
ENTRY = "kornia_tpose_body"  # the checkpoint's entry


def _regressor(seed=0):
    torch.manual_seed(seed)
    return KeypointRegressor(24, embed_dim=16, num_joints=24, num_betas=10, hidden=16)


def _loader(benchmark):
    train = SampleListDataset(benchmark.samples(benchmark.indices("train"),
                                                labels="keypoints"))
    return ResumableDataLoader(train, GroupBatchSampler(train.groups, train.frames,
                                                        frames_per_group=2, seed=1),
                               collate_fn=collate_samples)


def _trainer(root, steps):
    return pl.Trainer(max_steps=steps, default_root_dir=root, accelerator="cpu",
                      logger=False, enable_progress_bar=False, enable_model_summary=False,
                      enable_checkpointing=False)


@pytest.fixture(scope="module")
def trained(tiny_benchmark, tmp_path_factory):
    """A checkpoint of one update with the (neutral) synthetic body."""
    module = TexturePoseModule(_regressor(), synthetic_smpl(), config=CONFIG)
    root = tmp_path_factory.mktemp("body_ckpt")
    trainer = _trainer(root, 1)
    trainer.fit(module, _loader(tiny_benchmark))
    path = root / "model.ckpt"
    trainer.save_checkpoint(path)
    return path


def _file_fingerprint(gender):
    """The fingerprint from the model file's arrays (numpy, not the SMPL layer's buffers).

    The recipe the checkpoints record: SHA-256 over each of ``v_template``,
    ``shapedirs`` (``(N, 3, K)``), ``faces`` and ``parents`` (root ``-1``) in turn, its
    name and shape then its values as little-endian float32 / int64; 16 hex digits.
    """
    arrays = synthetic_smpl_arrays(gender)
    parents = arrays["kintree_table"][0].astype(np.int64)
    parents[0] = -1
    digest = hashlib.sha256()
    for name, value in (("v_template", arrays["v_template"].astype("<f4")),
                        ("shapedirs", arrays["shapedirs"].astype("<f4")),
                        ("faces", arrays["f"].astype("<i8")), ("parents", parents.astype("<i8"))):
        digest.update(f"{name}{tuple(value.shape)}".encode())
        digest.update(np.ascontiguousarray(value).tobytes())
    return digest.hexdigest()[:16]


def test_the_checkpoint_records_the_body_from_its_values(trained):
    saved = torch.load(trained, weights_only=True)
    assert saved[ENTRY] == {"kind": "SMPL", "num_vertices": synthetic_smpl().num_vertices,
                            "num_joints": 24, "num_betas": 10,
                            "fingerprint": _file_fingerprint("neutral")}
    assert _file_fingerprint("male") != _file_fingerprint("neutral")


def test_the_fingerprint_is_the_same_in_another_process(trained):
    """No state of the process (hash seeds, threads) goes into it."""
    code = ("import torch; from kornia_tpose.body.synthetic import synthetic_smpl; "
            "from kornia_tpose.body.protocol import body_identity; "
            "torch.set_num_threads(1); "
            "print(body_identity(synthetic_smpl(dtype=torch.float64))['fingerprint'])")
    env = {**os.environ, "PYTHONHASHSEED": "123", "OMP_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, timeout=300, check=True)
    assert done.stdout.strip() == torch.load(trained, weights_only=True)[ENTRY]["fingerprint"]


def _same_sizes_other_body():
    """The male synthetic SMPL: the neutral one's sizes, other values."""
    return synthetic_smpl(gender="male")


def _smpl(arrays, dtype=torch.float32):
    return SMPL(v_template=arrays["v_template"], shapedirs=arrays["shapedirs"],
                posedirs=arrays["posedirs"], j_regressor=arrays["J_regressor"],
                lbs_weights=arrays["weights"], faces=arrays["f"],
                parents=arrays["kintree_table"][0], dtype=dtype)


def _nudged_body():
    """The training's body with one template vertex moved by 1 mm."""
    arrays = synthetic_smpl_arrays("neutral")
    arrays["v_template"] = arrays["v_template"].copy()
    arrays["v_template"][100, 1] += 1e-3
    return _smpl(arrays)


def test_float32_and_float64_bodies_of_one_float64_file_are_the_same_body():
    """A file's float64 values that float32 cannot hold: the float32 body rounds them,
    the float64 one keeps them; both are the file's body (one fingerprint)."""
    from kornia_tpose.body.protocol import body_identity

    arrays = synthetic_smpl_arrays("neutral")
    rng = np.random.default_rng(0)
    for name in ("v_template", "shapedirs"):
        arrays[name] = arrays[name] + 1e-9 * rng.standard_normal(arrays[name].shape)
    single, double = _smpl(arrays, torch.float32), _smpl(arrays, torch.float64)
    assert not torch.equal(single.v_template.double(), double.v_template)  # not the same
    assert body_identity(single) == body_identity(double)
    assert body_identity(double)["fingerprint"] != _file_fingerprint("neutral")


@pytest.mark.parametrize("make", [_same_sizes_other_body, _nudged_body])
def test_load_from_checkpoint_refuses_another_body(trained, make):
    body = make()
    with pytest.raises(ValueError, match=r"^body: expected the body the checkpoint was "
                                         r"trained with \(SMPL with \d+ vertices, 24 joints, "
                                         r"10 betas, fingerprint [0-9a-f]{16}\), got SMPL "):
        TexturePoseModule.load_from_checkpoint(trained, regressor=_regressor(1), body=body)


def test_load_for_inference_refuses_another_body(trained):
    with pytest.raises(ValueError, match=r"^body: expected the body the checkpoint was "
                                         r"trained with"):
        TexturePoseModule.load_for_inference(trained, regressor=_regressor(1),
                                             body=_same_sizes_other_body())


def test_resuming_refuses_another_body(trained, tiny_benchmark, tmp_path):
    module = TexturePoseModule(_regressor(1), _same_sizes_other_body(), config=CONFIG)
    with pytest.raises(ValueError, match=r"^body: expected the body the checkpoint was "
                                         r"trained with"):
        _trainer(tmp_path, 2).fit(module, _loader(tiny_benchmark), ckpt_path=str(trained))


def test_the_same_body_in_float64_or_from_its_file_loads_quietly(trained, tmp_path):
    paths = write_synthetic_model(tmp_path / "model")
    for body in (synthetic_smpl(dtype=torch.float64), SMPL.from_file(paths.npz)):
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no warning that the body cannot be checked
            loaded = TexturePoseModule.load_from_checkpoint(trained, regressor=_regressor(1),
                                                            body=body)
            inference = TexturePoseModule.load_for_inference(trained, regressor=_regressor(2),
                                                             body=body)
        assert loaded.body is body and inference.body is body


def test_a_checkpoint_from_before_the_identity_loads_with_a_warning(trained, tmp_path):
    saved = torch.load(trained, weights_only=True)
    del saved[ENTRY]
    old = tmp_path / "old.ckpt"
    torch.save(saved, old)
    body = _same_sizes_other_body()  # nothing to tell it from the training's
    with pytest.warns(UserWarning, match=r"^body: the checkpoint records no identity of "
                                         r"the body .* cannot be checked"):
        TexturePoseModule.load_from_checkpoint(old, regressor=_regressor(1), body=body)
    with pytest.warns(UserWarning, match=r"cannot be checked"):
        TexturePoseModule.load_for_inference(old, regressor=_regressor(1), body=body)


#: The smallest train run (a few seconds on the CPU).
_SMALL = ["--subjects", "1", "--image-size", "8", "--groups-per-batch", "1",
          "--checkpoint-every", "1"]


def test_train_resume_refuses_another_body(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("KORNIA_TPOSE_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "run"
    assert main(["train", "--body", "synthetic", *_SMALL, "--steps", "1",
                 "--out", str(out)]) == 0
    last = out / "checkpoints" / "last.ckpt"
    male = write_synthetic_model(tmp_path / "male", gender="male")
    capsys.readouterr()
    assert main(["train", "--body", "smpl", "--smpl-path", str(male.npz), "--uv-obj",
                 str(male.obj), *_SMALL, "--steps", "2", "--resume", str(last),
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if "kornia-tpose train:" in ln]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(
        f"kornia-tpose train: error: --body: expected the body the run that wrote --resume "
        f"{last} trained with (SMPL with "), lines[0]
    assert f"got --body smpl --smpl-path {male.npz} (SMPL with " in lines[0]
    # the same body from its file resumes
    neutral = write_synthetic_model(tmp_path / "neutral")
    assert main(["train", "--body", "smpl", "--smpl-path", str(neutral.npz), "--uv-obj",
                 str(neutral.obj), *_SMALL, "--steps", "2", "--resume", str(last),
                 "--out", str(out)]) == 0
