"""Fixtures of the body tests: the synthetic model files and an smplx oracle."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest

from kornia_tpose.body.synthetic import write_synthetic_model


@pytest.fixture(scope="session")
def model_files(tmp_path_factory):
    """The synthetic neutral model written as .pkl / .npz / .obj (10 betas)."""
    return write_synthetic_model(tmp_path_factory.mktemp("synthetic_smpl"))


class Ch:
    """The test's own minimal ``chumpy.ch.Ch``: lets plain ``pickle`` (and smplx) read
    the official-style file without chumpy (independent of the library's stand-in)."""

    def __setstate__(self, state):
        self.__dict__.update(state)

    def __array__(self, dtype=None, copy=None):
        return np.asarray(self.x, dtype=dtype)

    def __getitem__(self, key):
        return np.asarray(self.x)[key]

    @property
    def shape(self):
        return np.shape(self.x)


Ch.__module__ = "chumpy.ch"  # so that tests can also write pickles referencing chumpy.ch.Ch


@pytest.fixture
def fake_chumpy(monkeypatch):
    """Install a stand-in ``chumpy`` package in ``sys.modules`` for this test only."""
    package = types.ModuleType("chumpy")
    module = types.ModuleType("chumpy.ch")
    module.Ch = Ch
    package.ch = module
    monkeypatch.setitem(sys.modules, "chumpy", package)
    monkeypatch.setitem(sys.modules, "chumpy.ch", module)
    return module
