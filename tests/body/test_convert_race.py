"""``convert-smpl a.pkl x.npz & convert-smpl b.pkl x.npz``: the later one keeps the earlier's.

Without ``--overwrite`` the destination is checked at the start and placed with a
link that fails if it exists by then; the other run's file is made to appear between
the two, deterministically (from the array validation, which runs between them).
"""

from __future__ import annotations

import pytest

from kornia_tpose.body import io as body_io
from kornia_tpose.body.io import convert_pkl_to_npz
from tests.cli_run import run_cli


@pytest.fixture
def src(tmp_path, model_files):
    path = tmp_path / "SMPL_MALE.pkl"
    path.write_bytes(model_files.pkl.read_bytes())
    return path


@pytest.fixture
def other_run_meanwhile(monkeypatch):
    """The other run's file appears at ``dst`` once this run has checked it."""
    validate = body_io.validate_smpl_arrays

    def appear(arrays, where):
        validate(arrays, where)
        body_io.Path(where).write_bytes(b"the other run's conversion")

    monkeypatch.setattr(body_io, "validate_smpl_arrays", appear)


def test_the_file_of_the_other_run_is_kept(tmp_path, src, other_run_meanwhile):
    dst = tmp_path / "race.npz"
    with pytest.raises(FileExistsError) as caught:
        convert_pkl_to_npz(src, dst, overwrite=False)
    assert str(caught.value).startswith(f"dst: expected a new file, got {dst}, which did not "
                                        "exist when the conversion started but does now")
    assert dst.read_bytes() == b"the other run's conversion"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["SMPL_MALE.pkl", "race.npz"]


def test_the_cli_fails_and_does_not_say_wrote(tmp_path, src, other_run_meanwhile, capsys):
    dst = tmp_path / "race.npz"
    status, out, err = run_cli(["convert-smpl", str(src), str(dst)], capsys)
    assert status == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    assert lines[0].startswith(f"kornia-tpose convert-smpl: error: dst: expected a new file, "
                               f"got {dst}")
    assert "--overwrite" in lines[0]
    assert dst.read_bytes() == b"the other run's conversion"


def test_with_overwrite_the_later_conversion_replaces_it(tmp_path, src, other_run_meanwhile):
    dst = tmp_path / "race.npz"
    convert_pkl_to_npz(src, dst, overwrite=True)
    assert dst.read_bytes()[:2] == b"PK"  # the .npz (a zip), not the other run's bytes
