"""A damaged converted Anny file (truncated, bad CRC): a clear error that names it.

The file is a stand-in written here (a compressed ``.npz`` like the converted one),
damaged in a temporary cache folder; the user's cache is never read or touched, and
the ``anny`` package is not needed.
"""

from __future__ import annotations

import zipfile

import numpy as np
import pytest

from kornia_tpose.body.anny import anny_body
from kornia_tpose.body.anny.convert import (
    FORMAT_VERSION,
    _installed_anny_version,
    converted_path,
    load_converted,
)


def _converted_like(path):
    """A compressed ``.npz`` with the converted file's format version and some arrays."""
    rng = np.random.default_rng(0)
    np.savez_compressed(path, v_template=rng.normal(size=(4000, 3)),
                        shapedirs=rng.normal(size=(4000, 3, 6)),
                        format_version=np.array(FORMAT_VERSION))
    return path


def _damage(path, how):
    data = bytearray(path.read_bytes())
    if how == "truncated":  # the reproducer: head -c of the file
        path.write_bytes(bytes(data[: len(data) // 3]))
    elif how == "bad crc":  # a byte flipped inside the first member's data
        with zipfile.ZipFile(path) as archive:
            info = archive.infolist()[0]
        start = info.header_offset + 30 + len(info.filename) + len(info.extra)
        data[start + info.compress_size // 2] ^= 0xFF
        path.write_bytes(bytes(data))
    else:  # not an npz at all
        path.write_bytes(b"not a zip archive" * 100)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    folder.mkdir()
    monkeypatch.setenv("KORNIA_TPOSE_CACHE", str(folder))
    return folder


@pytest.mark.parametrize("how", ["truncated", "bad crc", "garbage"])
def test_load_converted_names_a_damaged_file(cache, how):
    path = _converted_like(cache / "anny_0.0.0_f1.npz")
    assert load_converted(path)["format_version"] == FORMAT_VERSION  # intact: loads
    _damage(path, how)
    with pytest.raises(ValueError) as error:
        load_converted(path)
    message = str(error.value)
    assert message.startswith(f"path: {path} is a damaged converted Anny file")
    assert message.endswith("delete it to convert again")
    assert "\n" not in message


def test_anny_body_names_a_damaged_file(cache):
    # the file the installed anny (or, without it, the newest one) would use
    path = _converted_like(converted_path(_installed_anny_version() or "0.6.2", cache))
    _damage(path, "truncated")
    with pytest.raises(ValueError, match=r"damaged converted Anny file.*delete it to convert "
                       r"again"):
        anny_body(folder=cache, progress=False)
    with pytest.raises(ValueError, match=str(path)):
        anny_body(progress=False)  # $KORNIA_TPOSE_CACHE
    assert path.is_file()  # not removed behind the user's back


def test_load_converted_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_converted(tmp_path / "anny_0.0.0_f1.npz")
