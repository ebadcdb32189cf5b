"""The adversarial prior (HMR), shared by fitting and by Lightning training.

* :mod:`~kornia_tpose.training.prior.real_poses`: the pool of real poses and shapes the
  discriminator learns from;
* :mod:`~kornia_tpose.training.prior.adversarial`: the generator's term and one
  discriminator step.
"""
