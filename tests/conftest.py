"""Shared fixtures: devices, dtypes and a seeded random generator.

Use the ``device`` and ``dtype`` fixtures (every test that takes them runs on the CPU
and, when present, on CUDA; in float32 and float64), or the ``DEVICES`` / ``DTYPES``
lists with ``pytest.mark.parametrize`` directly.
"""

from __future__ import annotations

import pytest
import torch

DEVICES = [
    pytest.param("cpu", id="cpu"),
    pytest.param(
        "cuda",
        id="cuda",
        marks=[
            pytest.mark.cuda,
            pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device"),
        ],
    ),
]
DTYPES = [pytest.param(torch.float32, id="float32"), pytest.param(torch.float64, id="float64")]


@pytest.fixture(params=DEVICES)
def device(request: pytest.FixtureRequest) -> torch.device:
    """The device under test: ``cpu``, plus ``cuda`` when available."""
    return torch.device(request.param)


@pytest.fixture(params=DTYPES)
def dtype(request: pytest.FixtureRequest) -> torch.dtype:
    """The floating dtype under test: float32 and float64."""
    return request.param


@pytest.fixture
def generator() -> torch.Generator:
    """A CPU ``torch.Generator`` seeded with 0 (draw on the CPU, then move)."""
    return torch.Generator().manual_seed(0)


@pytest.fixture(scope="session")
def anny_cache(tmp_path_factory: pytest.TempPathFactory):
    """The Anny body converted once per session into a shared temporary cache folder.

    Skips the test when the ``anny`` package is not installed; its first conversion
    builds anny's own caches (about two minutes, see the body-models page).
    """
    pytest.importorskip("anny")
    from kornia_tpose.body.anny import convert_anny, find_converted

    folder = tmp_path_factory.getbasetemp() / "kornia_tpose_cache"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("KORNIA_TPOSE_CACHE", str(folder))
        if find_converted(folder) is None:
            convert_anny(folder, progress=True)
        yield folder


# ``--doctest-modules`` would import every conftest.py as a plain module named
# ``conftest`` and trip over the several of them; pytest loads them as conftests anyway.
collect_ignore_glob = ["conftest.py", "*/conftest.py"]
