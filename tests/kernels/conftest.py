"""What the tests of the native kernels share."""

from __future__ import annotations

import ctypes
import threading

import pytest

from kornia_tpose.kernels import parallel

_MEMBER = ctypes.CFUNCTYPE(None, ctypes.c_void_p)
_TEAM = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_uint, ctypes.c_uint)


class StandInTeam:
    """A stand-in for ``GOMP_parallel``: runs a kernel's team member on the threads asked
    for, all at once (Python threads; the member runs without the GIL), and records each
    team asked for as ``(size, flags)``.

    :meth:`use` makes the kernels share their work out over it (``threads`` threads),
    :meth:`alone` makes them run on the calling thread.
    """

    def __init__(self, monkeypatch: pytest.MonkeyPatch):
        self.requested: list[tuple[int, int]] = []
        self._monkeypatch = monkeypatch
        self._entry = _TEAM(self._run)  # kept alive as long as the stand-in

    def _run(self, member, data, size, flags):
        self.requested.append((size, flags))
        run = _MEMBER(member)
        others = [threading.Thread(target=run, args=(data,)) for _ in range(size - 1)]
        for thread in others:
            thread.start()
        run(data)
        for thread in others:
            thread.join()

    def use(self, threads: int) -> None:
        address = ctypes.cast(self._entry, ctypes.c_void_p).value
        self._monkeypatch.setattr(parallel, "openmp_team", lambda: (address, threads))

    def alone(self) -> None:
        self._monkeypatch.setattr(parallel, "openmp_team", lambda: (0, 1))


@pytest.fixture
def stand_in_team(monkeypatch) -> StandInTeam:
    """A :class:`StandInTeam` for the test (the kernels' team is restored after it)."""
    return StandInTeam(monkeypatch)
