"""The ``kornia-tpose`` subcommands that train, fit and demonstrate (``kornia_tpose.cli``).

* :mod:`~kornia_tpose.training.commands.fit`: ``kornia-tpose fit``;
* :mod:`~kornia_tpose.training.commands.train`: ``kornia-tpose train`` (Lightning);
* :mod:`~kornia_tpose.training.commands.demo`: ``kornia-tpose demo``, the paper's
  Table 1 ablation;
* :mod:`~kornia_tpose.training.commands.figures`: the pictures the demo and ``fit`` draw.
"""
