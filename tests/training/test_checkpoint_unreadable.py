"""Loading a file that is no readable TexturePoseModule checkpoint fails with one clear error.

``load_for_inference`` and ``load_from_checkpoint`` read the file before Lightning does
(``training.lightning.checkpoint.read_checkpoint``): a text file, a truncated
checkpoint, a pickle of something else or a folder name ``checkpoint_path`` and say what
was expected, instead of the unpickler's ``KeyError``, the zip reader's ``RuntimeError``
or an unrelated complaint about the configuration.
"""

from __future__ import annotations

import io
import pickle

import pytest
import torch

from kornia_tpose.models import KeypointRegressor
from kornia_tpose.training.lightning.module import TexturePoseModule

WHAT = (r"^checkpoint_path: expected a TexturePoseModule checkpoint \(kornia-tpose "
        r"train's, or a Lightning Trainer's\)")
EXPECTED = WHAT + ", got "


def _like_a_checkpoint() -> dict:
    return {"state_dict": {"regressor.w": torch.randn(64, 64)}, "global_step": 3,
            "hyper_parameters": {"config": {}}}


def _damaged(tmp_path, damage: str):
    path = tmp_path / f"{damage}.ckpt"
    if damage == "text":
        path.write_text("not a checkpoint\n" * 20)
    elif damage == "junk":
        path.write_bytes(b"junk\n")
    elif damage == "truncated":
        torch.save(_like_a_checkpoint(), path)
        path.write_bytes(path.read_bytes()[:3000])
    elif damage == "another pickle":
        torch.save({"a": 1}, path)
    elif damage == "no step count":
        torch.save({"state_dict": {}}, path)
    elif damage == "folder":
        path.mkdir()
    return path


LOADERS = ("load_for_inference", "load_from_checkpoint")


@pytest.mark.parametrize("loader", LOADERS)
@pytest.mark.parametrize("damage", ["text", "junk", "truncated", "another pickle",
                                    "no step count"])
def test_a_file_that_is_no_checkpoint_is_named(tmp_path, synthetic_body_and_layout, loader,
                                                damage):
    body, _ = synthetic_body_and_layout
    path = _damaged(tmp_path, damage)
    why = "which is not one" if damage in ("another pickle", "no step count") else \
        "which cannot be read as one"
    with pytest.raises(ValueError, match=EXPECTED + f".*{why}"):
        getattr(TexturePoseModule, loader)(path, regressor=KeypointRegressor(24), body=body)


@pytest.mark.parametrize("loader", LOADERS)
def test_an_empty_file_is_named_as_such(tmp_path, synthetic_body_and_layout, loader):
    # torch.load's reason was "EOFError: EOFError"
    body, _ = synthetic_body_and_layout
    path = tmp_path / "empty.ckpt"
    path.write_bytes(b"")
    with pytest.raises(ValueError, match=EXPECTED + r".*empty\.ckpt, which is empty \(0 bytes"):
        getattr(TexturePoseModule, loader)(path, regressor=KeypointRegressor(24), body=body)


@pytest.mark.parametrize("loader", LOADERS)
def test_a_folder_and_a_missing_file_are_named(tmp_path, synthetic_body_and_layout, loader):
    body, _ = synthetic_body_and_layout
    load = getattr(TexturePoseModule, loader)
    with pytest.raises(ValueError, match=r"^checkpoint_path: expected a checkpoint file, "
                                         r"got .*, which is a folder"):
        load(_damaged(tmp_path, "folder"), regressor=KeypointRegressor(24), body=body)
    with pytest.raises(FileNotFoundError, match=r"^checkpoint_path: .* does not exist"):
        load(tmp_path / "none.ckpt", regressor=KeypointRegressor(24), body=body)


@pytest.mark.parametrize("loader", LOADERS)
def test_a_file_object_that_is_no_checkpoint_is_named_and_put_back(synthetic_body_and_layout,
                                                                    loader):
    body, _ = synthetic_body_and_layout
    stream = io.BytesIO(b"xx" + b"junk" * 10)
    stream.seek(2)
    with pytest.raises(ValueError, match=EXPECTED + ".*which cannot be read as one"):
        getattr(TexturePoseModule, loader)(stream, regressor=KeypointRegressor(24), body=body)
    assert stream.tell() == 2


class _Unlisted:
    """An object torch.load(weights_only=True) refuses (a subclass's hyperparameter)."""


def _with_other_objects(tmp_path, body):
    regressor = KeypointRegressor(24)
    path = tmp_path / "other.ckpt"
    torch.save({"state_dict": {f"regressor.{k}": v for k, v in regressor.state_dict().items()},
                "global_step": 1, "pytorch-lightning_version": "2.6.6",
                "hyper_parameters": {"config": {"weights": {"keypoints": 1.0}},
                                     "extra": _Unlisted()}}, path)
    return path


def test_a_checkpoint_holding_other_objects_is_named_or_left_to_lightning(
        tmp_path, synthetic_body_and_layout):
    """load_for_inference reads weights only and says why; load_from_checkpoint defers.

    Lightning's own loader decides for load_from_checkpoint, as it did before this
    library read checkpoints first: refused by default, loaded with weights_only=False.
    """
    body, _ = synthetic_body_and_layout
    path = _with_other_objects(tmp_path, body)
    with pytest.raises(ValueError, match=WHAT + r" of tensors and plain data, got .*also "
                       r"holds other objects \(GLOBAL .*_Unlisted\); reading it runs code"):
        TexturePoseModule.load_for_inference(path, regressor=KeypointRegressor(24), body=body)
    with pytest.raises(pickle.UnpicklingError, match="Weights only load failed"):
        TexturePoseModule.load_from_checkpoint(path, regressor=KeypointRegressor(24), body=body)
    with pytest.warns(UserWarning, match="records no identity of the body"):
        module = TexturePoseModule.load_from_checkpoint(
            path, regressor=KeypointRegressor(24), body=body, weights_only=False)
    assert module.config.weights.keypoints == 1.0
