"""Training a regressor with PyTorch Lightning (the ``train`` extra).

* :mod:`~kornia_tpose.training.lightning.module`: the Lightning module and its config;
* :mod:`~kornia_tpose.training.lightning.random_state`: the random state a checkpoint
  holds, so that a resumed run repeats an uninterrupted one;
* :mod:`~kornia_tpose.training.lightning.protocol`: the paper's training protocol
  (Tables 1 and 5) on the synthetic benchmark.

This ``__init__`` imports nothing, so that the subpackage's name can be imported
without pytorch-lightning; its modules need it.
"""
