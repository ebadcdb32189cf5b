"""Optimisation-based fitting: per-frame body parameters from images and 2D keypoints.

* :mod:`~kornia_tpose.training.fitting.fit`: :func:`~kornia_tpose.training.fitting.fit.fit_frames`;
* :mod:`~kornia_tpose.training.fitting.depth_ambiguity`: the limbs' depth ambiguities
  it resolves, and a texture score that hiding cannot lower.
"""
