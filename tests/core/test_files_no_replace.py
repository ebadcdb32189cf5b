"""``atomic_write(replace=False)``: a file that appeared while writing is kept, never replaced.

Two writers of one new path, interleaved deterministically: the second one's file
appears inside the first one's ``with`` block (after the first checked the path was
free, before its rename), as with ``convert-smpl a.pkl x.npz & convert-smpl b.pkl x.npz``.
"""

from __future__ import annotations

import errno
import os

import pytest

from kornia_tpose.core import files
from kornia_tpose.core.files import atomic_write, place_new


def test_a_file_that_appeared_meanwhile_is_kept(tmp_path):
    target = tmp_path / "a.npz"
    with pytest.raises(FileExistsError, match="expected a new file") as caught:
        with atomic_write(target, replace=False) as handle:
            handle.write(b"the later run")
            target.write_bytes(b"the other run")  # it finishes first
    assert str(target) in str(caught.value)
    assert target.read_bytes() == b"the other run"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz"]  # no temporary file


def test_replace_true_still_replaces(tmp_path):
    target = tmp_path / "a.npz"
    with atomic_write(target) as handle:
        handle.write(b"the later run")
        target.write_bytes(b"the other run")
    assert target.read_bytes() == b"the later run"


def test_a_new_path_is_written(tmp_path):
    target = tmp_path / "a.npz"
    with atomic_write(target, replace=False) as handle:
        handle.write(b"whole")
    assert target.read_bytes() == b"whole"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz"]


@pytest.mark.parametrize("existing", ["file", "folder", "broken link"])
def test_place_new_never_replaces(tmp_path, existing):
    source, target = tmp_path / "s", tmp_path / "t"
    source.write_bytes(b"new")
    if existing == "file":
        target.write_bytes(b"old")
    elif existing == "folder":
        target.mkdir()
    else:
        target.symlink_to(tmp_path / "nowhere")
    with pytest.raises(FileExistsError):
        place_new(source, target)
    assert source.read_bytes() == b"new"
    assert target.is_symlink() if existing == "broken link" else (
        target.is_dir() if existing == "folder" else target.read_bytes() == b"old")


@pytest.mark.parametrize("present", [False, True])
def test_without_hard_links_the_name_is_claimed_exclusively(tmp_path, monkeypatch, present):
    def no_links(*args, **kwargs):
        raise OSError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(files.os, "link", no_links)
    source, target = tmp_path / "s", tmp_path / "t"
    source.write_bytes(b"new")
    if present:
        target.write_bytes(b"old")
        with pytest.raises(FileExistsError):
            place_new(source, target)
        assert target.read_bytes() == b"old" and source.read_bytes() == b"new"
    else:
        place_new(source, target)
        assert target.read_bytes() == b"new" and not source.exists()
        assert sorted(os.listdir(tmp_path)) == ["t"]
