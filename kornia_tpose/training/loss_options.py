"""The loss options that the fitting and the training configs share, checked in one place.

:class:`~kornia_tpose.training.fitting.fit.FitConfig` (per-frame fitting) and
:class:`~kornia_tpose.training.lightning.module.TexturePoseConfig` (training) both hold
the loss weights and the texture term's options. Each reads them through this module,
so that a field means the same to both and is refused by both in the same words:

* :func:`default_weights`: each consumer's default
  :class:`~kornia_tpose.losses.composite.LossWeights`;
* :func:`check_loss_options`: the checks of the shared fields (:data:`SHARED_FIELDS`).

Convention:
    ``weights`` given as a mapping means what it means to
    :class:`~kornia_tpose.losses.composite.TexturePoseLoss`: the terms it names, every
    other term 0 (:meth:`~kornia_tpose.losses.composite.LossWeights.from_mapping`), so
    ``{"texture": 1.0}`` is the texture term alone, in either config.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal

from kornia_tpose.core.check import check_choice, check_nonnegative
from kornia_tpose.losses.composite import LossWeights
from kornia_tpose.losses.penalties import PENALTIES

__all__ = ["SHARED_FIELDS", "check_loss_options", "default_weights"]

#: The fields that :class:`~kornia_tpose.training.fitting.fit.FitConfig` and
#: :class:`~kornia_tpose.training.lightning.module.TexturePoseConfig` share, which
#: :func:`check_loss_options` checks.
SHARED_FIELDS: tuple[str, ...] = (
    "weights", "lr", "discriminator_lr", "texture_penalty", "texture_blur", "texture_start",
    "photometric", "silhouette_points",
)


def default_weights(consumer: Literal["fitting", "training"]) -> LossWeights:
    """The default loss weights of a config.

    Args:
        consumer: ``"fitting"`` (:class:`~kornia_tpose.training.fitting.fit.FitConfig`:
            keypoints 1 and the shape prior ``betas_norm`` 1e-3) or ``"training"``
            (:class:`~kornia_tpose.training.lightning.module.TexturePoseConfig`:
            keypoints 1, texture 1, shape 0.1, adversarial 0.01, SMPL parameters 1 and
            3D joints 1).

    Returns:
        A new :class:`~kornia_tpose.losses.composite.LossWeights` (the caller may
        change it).

    Raises:
        ValueError: on another ``consumer``.

    Example:
        >>> default_weights("fitting").betas_norm
        0.001
    """
    check_choice(consumer, ("fitting", "training"), "consumer")
    if consumer == "fitting":
        return LossWeights(keypoints=1.0, betas_norm=1e-3)
    return LossWeights(keypoints=1.0, texture=1.0, shape=0.1, adversarial=0.01, smpl=1.0,
                       joints3d=1.0)


def check_loss_options(config: object, owner: str) -> LossWeights:
    """Check the shared fields (:data:`SHARED_FIELDS`) of a config; return its weights.

    For a config's ``__post_init__``: ``self.weights = check_loss_options(self,
    "FitConfig")``. Every error names ``<owner>.<field>``, what was expected and what
    came.

    * ``weights``: a :class:`~kornia_tpose.losses.composite.LossWeights`, or a mapping
      term name -> weight, which becomes
      ``LossWeights.from_mapping(value, "<owner>.weights")`` (the names left out get
      0, as :class:`~kornia_tpose.losses.composite.TexturePoseLoss` reads a mapping);
    * ``lr``, ``discriminator_lr``: finite numbers ``>= 0`` (0 evaluates without
      moving);
    * ``texture_penalty``: one of ``"l1"``, ``"l2"``, ``"charbonnier"``;
    * ``texture_blur``: a finite number ``>= 0`` (pixels);
    * ``texture_start``, ``silhouette_points``: integers ``>= 0``;
    * ``photometric``: a bool.

    Args:
        config: the config (any object with the :data:`SHARED_FIELDS` attributes).
        owner: its class name, for the messages.

    Returns:
        ``config.weights`` as a :class:`~kornia_tpose.losses.composite.LossWeights`
        (the same object when it already is one).

    Raises:
        TypeError: on ``weights`` that are neither weights nor a mapping (or a weight
            that is no number), a ``photometric`` that is no bool, or a config without
            one of the shared fields.
        ValueError: on any other value outside what is listed above (an unknown term
            name or a negative weight included).

    Example:
        >>> from types import SimpleNamespace
        >>> config = SimpleNamespace(weights={"texture": 1.0}, lr=0.01, discriminator_lr=1e-3,
        ...                          texture_penalty="l1", texture_blur=1.0, texture_start=0,
        ...                          photometric=False, silhouette_points=2000)
        >>> check_loss_options(config, "MyConfig").keypoints
        0.0
        >>> config.texture_blur = -1.0
        >>> check_loss_options(config, "MyConfig")
        Traceback (most recent call last):
        ...
        ValueError: MyConfig.texture_blur: expected a finite number >= 0 (pixels), got -1.0
    """
    missing = [name for name in SHARED_FIELDS if not hasattr(config, name)]
    if missing:
        raise TypeError(f"{owner}: expected a config with the fields {list(SHARED_FIELDS)}, "
                        f"got one without {missing}")
    weights = config.weights
    if isinstance(weights, Mapping):  # as a checkpoint's hyperparameters or a file hold it
        weights = LossWeights.from_mapping(weights, f"{owner}.weights")
    elif not isinstance(weights, LossWeights):
        raise TypeError(f"{owner}.weights: expected a LossWeights or a mapping of term names "
                        f"to weights, got {type(weights).__name__}")
    for name in ("lr", "discriminator_lr"):
        check_nonnegative(getattr(config, name), f"{owner}.{name}",
                          "a finite number >= 0 (a learning rate)")
    check_choice(config.texture_penalty, PENALTIES, f"{owner}.texture_penalty")
    check_nonnegative(config.texture_blur, f"{owner}.texture_blur",
                      "a finite number >= 0 (pixels)")
    check_nonnegative(config.texture_start, f"{owner}.texture_start", "an integer >= 0",
                      integer=True)
    check_nonnegative(config.silhouette_points, f"{owner}.silhouette_points",
                      "an integer >= 0 (vertices)", integer=True)
    if not isinstance(config.photometric, bool):
        raise TypeError(f"{owner}.photometric: expected a bool, got {config.photometric!r}")
    return weights
