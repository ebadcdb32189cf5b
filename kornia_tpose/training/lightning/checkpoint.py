"""The checkpoints of :class:`~kornia_tpose.training.lightning.module.TexturePoseModule`.

What the module keeps in a checkpoint besides the weights, and the checks of loading one.

A checkpoint records the identity of the body the module trained with
(:func:`~kornia_tpose.body.protocol.body_identity`; loading refuses another body) and
every process's random state; a fit stopped within an epoch is saved so that resuming
trains the rest of that epoch. The constructor
arguments that loading needs again (the mapper, the discriminator) are checked against
what the checkpoint holds before Lightning builds the module.
"""

from __future__ import annotations

import pickle
from collections.abc import Mapping
from pathlib import Path

import torch
from pytorch_lightning.utilities import rank_zero_warn

from kornia_tpose.body.protocol import BodyModel, body_identity
from kornia_tpose.training.lightning.config import TexturePoseConfig

__all__ = ["read_checkpoint"]

_RANDOM_STATE = "kornia_tpose_random_state"  # the checkpoint's entry: one state per rank
_BODY = "kornia_tpose_body"  # the checkpoint's entry: the identity of the body trained with

def _describe_body(identity: Mapping) -> str:
    """``identity`` (:func:`~kornia_tpose.body.protocol.body_identity`'s) in words."""
    vertices = identity.get("num_vertices")
    sizes = [] if vertices is None else [f"{vertices} vertices"]
    sizes += [f"{identity.get('num_joints')} joints", f"{identity.get('num_betas')} betas"]
    return (f"{identity.get('kind')} with {', '.join(sizes)}, fingerprint "
            f"{identity.get('fingerprint')}")


def _body_mismatch(checkpoint: Mapping, body: BodyModel,
                   warn: bool = True) -> tuple[str, str] | None:
    """``(trained with, given)`` in words when ``body`` is not the checkpoint's body.

    ``None`` when it is, or when the checkpoint records no body (written before the
    identity was recorded: nothing to compare; ``warn``: with a warning that says so).
    """
    saved = checkpoint.get(_BODY)
    if not isinstance(saved, Mapping):
        if warn:
            rank_zero_warn(
                "body: the checkpoint records no identity of the body it was trained with "
                "(written by an earlier version of kornia-tpose), so the body given cannot "
                "be checked against it; make sure it is the training's (the same model "
                "file), and save the checkpoint again to record it", stacklevel=4)
        return None
    given = body_identity(body)
    keys = ("kind", "num_vertices", "num_joints", "num_betas", "fingerprint")
    if all(saved.get(key) == given[key] for key in keys):
        return None
    return _describe_body(saved), _describe_body(given)


def _check_body(checkpoint: Mapping, body: BodyModel) -> None:
    """Refuse a ``body`` other than the one ``checkpoint`` was trained with.

    Raises:
        ValueError: naming ``body``, with the checkpoint's body and the one given.
    """
    mismatch = _body_mismatch(checkpoint, body)
    if mismatch is not None:
        raise ValueError(
            f"body: expected the body the checkpoint was trained with ({mismatch[0]}), got "
            f"{mismatch[1]}: its weights fit that body only (another gender or model file "
            "with the same sizes gives silently wrong poses); pass the training's body "
            "(the same model file)")


def _reopen_stopped_epoch(checkpoint: dict, batches_per_epoch: int | float | None) -> None:
    """Make a checkpoint of a fit stopped within an epoch resume within that epoch.

    When ``fit`` stops before an epoch's batches are done (``max_steps`` reached,
    early stopping), Lightning closes the epoch anyway: a checkpoint saved then (after
    ``fit`` returned, or in ``on_train_end``) counts it as completed, so a run resumed
    from it starts the next epoch while the data loader's saved position (a
    :class:`~kornia_tpose.training.data.loader.ResumableDataLoader`'s ``{"epoch",
    "batches"}``) is within the stopped one: the rest of that epoch would never be
    trained. This puts the loop counters back to where a checkpoint saved after that
    epoch's last trained batch has them (Lightning's ``on_train_batch_end`` form), so
    the resumed run trains the rest of the epoch first, as the uninterrupted run does.

    Changed only when every saved loader position is the same ``(epoch e, batches b)``
    with ``0 < b < batches_per_epoch`` and the counters say epoch ``e`` is completed
    after ``b`` batches; anything else (a checkpoint taken during training, at an
    epoch's end, with a loader that saves no position) is left as it is.
    """
    loop = checkpoint.get("loops", {}).get("fit_loop") if isinstance(
        checkpoint.get("loops"), dict) else None
    if not isinstance(loop, dict) or not batches_per_epoch:
        return
    try:
        epochs = loop["epoch_progress"]
        batches = loop["epoch_loop.batch_progress"]
        stepped = loop["epoch_loop.state_dict"]
        loaders = loop["state_dict"]["combined_loader"]
        positions = {(int(s["epoch"]), int(s["batches"])) for s in loaders}
    except (KeyError, TypeError, ValueError):
        return
    if len(positions) != 1 or len(loaders) == 0:
        return
    (epoch, done), = positions
    if not 0 < done < batches_per_epoch or batches.get("is_last_batch"):
        return
    e_cur, e_tot = epochs["current"], epochs["total"]
    b_cur, b_tot = batches["current"], batches["total"]
    closed = all(e_cur[k] == epoch + 1 for k in ("ready", "started", "processed", "completed"))
    closed = closed and e_tot["processed"] == e_tot["completed"] == e_tot["started"]
    after = all(b_cur[k] == done for k in ("ready", "started", "processed", "completed"))
    after = after and b_tot["completed"] == b_tot["processed"] and b_tot["completed"] > 0
    if not (closed and after):
        return
    for progress in (e_cur, e_tot):
        progress["processed"] -= 1
        progress["completed"] -= 1
    b_cur["completed"] -= 1
    b_tot["completed"] -= 1
    if isinstance(stepped, dict) and stepped.get("_batches_that_stepped", 0) > 0:
        stepped["_batches_that_stepped"] -= 1
    checkpoint["epoch"] = epoch


#: What the module's loading methods expect (``kornia-tpose train`` names its own runs).
_MODULE_CHECKPOINT = ("a TexturePoseModule checkpoint (kornia-tpose train's, or a Lightning "
                      "Trainer's)")


class _OtherObjects(ValueError):
    """A readable pickle that holds objects ``torch.load(weights_only=True)`` refuses."""


def _unreadable(name: str, path, error: Exception, expected: str) -> ValueError:
    """The error for a file ``torch.load`` cannot read as a checkpoint, naming ``name``."""
    if isinstance(error, pickle.UnpicklingError) and "Unsupported global" in str(error):
        found = str(error).split("Unsupported global: ", 1)[1].split(" ", 2)[:2]
        return _OtherObjects(
            f"{name}: expected {expected} of tensors and plain data, got {path}, which "
            f"also holds other objects ({' '.join(found).rstrip('.')}); reading it runs "
            "code from the file (weights_only=False): do that only for a file you trust")
    reason = str(error).split(". ")[0].strip()[:200] or type(error).__name__
    return ValueError(f"{name}: expected {expected}, got {path}, which cannot be read as one "
                      f"(damaged, truncated or not a checkpoint: {type(error).__name__}: "
                      f"{reason})")


def _check_is_module_checkpoint(saved: object, path, name: str, needs_config: bool,
                                expected: str) -> None:
    """Refuse a readable file without a Lightning checkpoint's weights and step count.

    ``needs_config``: the module's configuration (``hyper_parameters["config"]``) is
    required too (to resume a run; loading may be given one instead).
    """
    what = "configuration, weights and step count" if needs_config else "weights and step count"
    if isinstance(saved, dict) and isinstance(saved.get("state_dict"), dict) \
            and isinstance(saved.get("global_step"), int):
        hparams = saved.get("hyper_parameters")
        config = hparams.get("config") if isinstance(hparams, dict) else None
        if isinstance(config, dict) or not needs_config:
            return
    raise ValueError(f"{name}: expected {expected}, got {path}, which is not one (it has no "
                     f"TexturePoseModule {what})")


def _load(source, path, name: str, map_location, needs_config: bool, expected: str) -> dict:
    """``torch.load`` of ``source`` (a path or a file object), weights only, checked."""
    try:
        saved = torch.load(source, map_location=map_location or "cpu", weights_only=True)
    except Exception as error:  # the unpickler's KeyError, the zip reader's RuntimeError, ...
        raise _unreadable(name, path, error, expected) from None
    _check_is_module_checkpoint(saved, path, name, needs_config, expected)
    return saved


def read_checkpoint(path, name: str = "checkpoint_path", map_location=None,
                    needs_config: bool = True,
                    expected: str = "a checkpoint written by kornia-tpose train") -> dict:
    """A local checkpoint of the module, read (on the CPU unless ``map_location``).

    ``name`` is the argument or option the path came from, ``expected`` what the errors
    say was expected.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ValueError: naming ``name`` (the argument or option the path came from), when
            ``path`` is a folder, cannot be read as a checkpoint (a text file, a truncated
            one: what ``torch.load`` raises is summarised) or is not one of
            :class:`~kornia_tpose.training.lightning.module.TexturePoseModule` (no
            weights and step count, or, with ``needs_config``, no configuration).
    """
    file = Path(path)
    if file.is_dir():
        raise ValueError(f"{name}: expected a checkpoint file, got {path}, which is a folder")
    if not file.is_file():
        raise FileNotFoundError(f"{name}: {path} does not exist")
    if file.stat().st_size == 0:  # torch.load would say "EOFError: EOFError"
        raise ValueError(f"{name}: expected {expected}, got {path}, which is empty (0 bytes; "
                         "a copy or a write that did not finish?)")
    return _load(file, path, name, map_location, needs_config, expected)


def _first_non_finite(state_dict: Mapping, prefixes: tuple[str, ...]) -> tuple[str, str] | None:
    """``(name, what)`` of the first floating tensor under ``prefixes`` with non-finite values.

    ``what`` says how many of its values are NaN and how many infinite; ``None`` when
    every such tensor is finite.
    """
    for name, value in state_dict.items():
        if not (isinstance(name, str) and name.startswith(prefixes)):
            continue
        if not (isinstance(value, torch.Tensor) and value.is_floating_point()):
            continue
        finite = torch.isfinite(value)
        if bool(finite.all()):
            continue
        nan = int(torch.isnan(value).sum())
        return name, (f"{nan} NaN and {int((~finite).sum()) - nan} infinite of its "
                      f"{value.numel()} values")
    return None


def _check_finite_weights(saved: Mapping, path, name: str = "checkpoint_path",
                         prefixes: tuple[str, ...] = ("regressor.", "discriminator.")) -> None:
    """Refuse a checkpoint (:func:`read_checkpoint`'s) whose weights are not all finite.

    The weights of ``prefixes`` (the regressor's and the discriminator's) are checked:
    a run that diverged saves NaN weights, and going on from them fails at the first
    step as if the new run diverged.

    Raises:
        ValueError: naming ``name``, ``path`` and the first non-finite parameter.
    """
    found = _first_non_finite(saved.get("state_dict") or {}, prefixes)
    if found is not None:
        raise ValueError(f"{name}: expected a checkpoint with finite weights, got {path}, "
                         f"whose {found[0]} holds non-finite values ({found[1]}): it was "
                         "saved after the training diverged; use an earlier checkpoint of "
                         "that run, or start a new run")


def _peek_checkpoint(path, map_location=None, lenient: bool = False) -> dict | None:
    """The checkpoint that Lightning is about to load, read first for the loading checks.

    A local file goes through :func:`read_checkpoint` (its errors name
    ``checkpoint_path``); a file object is read likewise and put back where it was, for
    Lightning to read it again; another path (a URL, a remote file system) gives
    ``None``: Lightning reads it. ``lenient``: a checkpoint holding objects other than
    tensors and plain data (a subclass's hyperparameters) gives ``None`` too, for
    Lightning to load as it would without this library's checks.
    """
    name = "checkpoint_path"
    if isinstance(path, str) and "://" in path:
        return None  # remote: Lightning's loader reads it
    try:
        if not hasattr(path, "read"):
            return read_checkpoint(path, name, map_location, needs_config=False,
                                   expected=_MODULE_CHECKPOINT)
        if not (hasattr(path, "seek") and hasattr(path, "tell")):
            raise ValueError(f"{name}: expected a path or a seekable file")
        where = path.tell()
        try:
            return _load(path, path, name, map_location, False, _MODULE_CHECKPOINT)
        finally:
            path.seek(where)
    except _OtherObjects:
        if lenient:
            return None
        raise


def _check_discriminator(weights: Mapping, given: bool, who: str) -> None:
    """A clear error when the checkpoint's and the module's discriminators do not match."""
    saved = any(k.startswith("discriminator.") for k in weights)
    if saved and not given:
        raise TypeError(
            f"discriminator: the checkpoint holds a discriminator's weights (trained with the "
            f"adversarial prior, kornia-tpose train's default) but {who}: pass "
            "discriminator=PoseShapeDiscriminator(body.num_joints - 1, body.num_betas) and "
            "real_poses=... as in training to go on training (load_from_checkpoint(..., "
            "strict=False) leaves the discriminator out), or load the regressor alone with "
            "TexturePoseModule.load_for_inference(path, regressor=..., body=...) to predict")
    if given and not saved:
        raise ValueError(
            f"discriminator: one was given ({who}) but the checkpoint holds no discriminator "
            "weights (trained without the adversarial prior): leave discriminator and "
            "real_poses out")


def _check_loading_arguments(config, weights: Mapping, kwargs: Mapping, strict) -> None:
    """load_from_checkpoint's checks of the constructor arguments against the checkpoint."""
    if isinstance(config, Mapping):
        try:
            config = TexturePoseConfig(**config)
        except (TypeError, ValueError):
            config = None  # the constructor names what is wrong with it
    elif config is None:
        config = TexturePoseConfig()  # as the constructor does
    texture = config.weights.texture if isinstance(config, TexturePoseConfig) else 0.0
    if texture > 0 and kwargs.get("mapper") is None:
        raise TypeError(
            f"mapper: required: the checkpoint's config has weights.texture = {texture} > 0, "
            "so the training module needs the TextureMapper the training had; pass mapper=..., "
            "or config={'weights': {'texture': 0.0}} to go on without the texture term, or "
            "load the regressor alone with TexturePoseModule.load_for_inference(path, "
            "regressor=..., body=...) to predict")
    if strict is not False:
        given = kwargs.get("discriminator") is not None
        _check_discriminator(weights, given, "load_from_checkpoint" if given else
                             "load_from_checkpoint got none")
