"""Data plumbing: the sample protocol, the files it is read from, and batching.

* :mod:`~kornia_tpose.training.data.dataset`: the
  :class:`~kornia_tpose.training.data.dataset.PoseSample` every dataset yields, and
  its collation into a batch;
* :mod:`~kornia_tpose.training.data.folder`, :mod:`~kornia_tpose.training.data.spin_data`
  and :mod:`~kornia_tpose.training.data.image_files`: a data folder, SPIN's ``.npz``
  files, and the checked reading of the image files both point to;
  :mod:`~kornia_tpose.training.data.spin_groups`: the clips of a SPIN file;
* :mod:`~kornia_tpose.training.data.sampler` and :mod:`~kornia_tpose.training.data.loader`:
  group-aware batching and a loader whose position survives a checkpoint;
* :mod:`~kornia_tpose.training.data.datamodule`: all of it as a Lightning data module
  (the ``train`` extra).
"""
