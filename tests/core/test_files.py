"""Files written whole or not at all (kornia_tpose.core.files)."""

from __future__ import annotations

import pytest

from kornia_tpose.core.files import atomic_write


def _names(folder):
    return sorted(p.name for p in folder.iterdir())


def test_the_content_replaces_the_file_and_no_temporary_file_stays(tmp_path):
    target = tmp_path / "a.bin"
    target.write_bytes(b"old")
    with atomic_write(target) as handle:
        handle.write(b"new")
        assert target.read_bytes() == b"old"  # nothing visible before the block ends
        assert len(_names(tmp_path)) == 2
    assert target.read_bytes() == b"new" and _names(tmp_path) == ["a.bin"]


@pytest.mark.parametrize("error", [ValueError("boom"), KeyboardInterrupt()])
def test_a_failure_keeps_the_old_file_and_leaves_nothing(tmp_path, error):
    target = tmp_path / "a.bin"
    target.write_bytes(b"old")
    with pytest.raises(type(error)), atomic_write(target) as handle:
        handle.write(b"half of the ne")
        raise error
    assert target.read_bytes() == b"old" and _names(tmp_path) == ["a.bin"]


def test_two_writers_of_one_file_do_not_mix(tmp_path):
    target = tmp_path / "a.bin"
    with atomic_write(target) as first, atomic_write(target) as second:
        first.write(b"first " * 100)
        second.write(b"second " * 100)
    assert target.read_bytes() == b"first " * 100  # the last to finish, whole
    assert _names(tmp_path) == ["a.bin"]


def test_a_missing_folder_is_an_error_and_writes_nothing(tmp_path):
    with pytest.raises(FileNotFoundError), atomic_write(tmp_path / "no" / "a.bin") as handle:
        handle.write(b"x")
    assert _names(tmp_path) == []
