"""Data generation: the synthetic benchmark's people, their motion and their clothing.

* :mod:`~kornia_tpose.training.synthetic.motion`: procedural poses and motion clips;
* :mod:`~kornia_tpose.training.synthetic.clothing`: procedural clothing texture maps;
* :mod:`~kornia_tpose.training.synthetic.benchmark`: the subjects rendered in motion,
  as :class:`~kornia_tpose.training.data.dataset.PoseSample` lists.
"""
