"""Loading a file that is no readable TexturePoseModule checkpoint fails with one clear error.

``load_for_inference`` and ``load_from_checkpoint`` read the file before Lightning does
(``training.lightning.checkpoint.read_checkpoint``): a text file, a truncated
checkpoint, a pickle of something else or a folder name ``checkpoint_path`` and say what
was expected, instead of the unpickler's ``KeyError``, the zip reader's ``RuntimeError``
or an unrelated complaint about the configuration.
"""

from __future__ import annotations

import io

import pytest
import torch

from kornia_tpose.models import KeypointRegressor
from kornia_tpose.training.lightning.module import TexturePoseModule

EXPECTED = (r"^checkpoint_path: expected a TexturePoseModule checkpoint \(kornia-tpose "
            r"train's, or a Lightning Trainer's\), got ")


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
