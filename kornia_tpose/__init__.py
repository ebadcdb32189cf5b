"""kornia-tpose: TexturePose supervision for human mesh estimation on PyTorch and kornia."""

__version__ = "0.1.0"
