"""Strict OBJ parsing: every malformed record is an OBJFileError with file:line (issue 14)."""

import re

import pytest

from kornia_tpose.texture import OBJFileError, TextureMapper, load_uv_obj

GOOD = ["v 0 0 0", "v 1 0 0", "v 0 1 0", "vt 0 0", "vt 1 0", "vt 0 1", "f 1/1 2/2 3/3"]


def _write(tmp_path, lines):
    path = tmp_path / "mesh.obj"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("line, index, message", [
    # the reproducer: three 'v x y' lines were reshaped into 2 vertices
    ("v 0 1", 1, r"a 'v' record needs 3 to 7 numbers \(x y z \[w\] or x y z r g b\), got 2"),
    ("v", 0, r"a 'v' record needs 3 to 7 numbers .*got 0"),
    ("v 0 1 2 3 4", 2, r"a 'v' record needs 3, 4, 6 or 7 numbers, got 5"),
    ("v 0 x 0", 0, r"'v' expected numbers \(x y z \[w\] or x y z r g b\), got 'x'"),
    ("v 0 nan 0", 1, r"'v' expected finite numbers .*got 'nan'"),
    ("v inf 0 0", 2, r"'v' expected finite numbers .*got 'inf'"),
    ("vt 0.5", 3, r"a 'vt' record needs 2 to 3 numbers \(u v \[w\]\), got 1"),
    ("vt 0.5 y", 4, r"'vt' expected numbers \(u v \[w\]\), got 'y'"),
    # the reproducer: a NaN or out-of-range vt gave an atlas with 0 valid texels
    ("vt nan 0.5", 5, r"'vt' expected finite numbers \(u v \[w\]\), got 'nan'"),
    ("vt 0.5 -inf", 3, r"'vt' expected finite numbers"),
    ("vt 1.5 0.5", 4, r"'vt' expected texture coordinates in \[0, 1\] .*got \[1.5, 0.5\]"),
    ("vt 0.5 -0.01", 5, r"'vt' expected texture coordinates in \[0, 1\]"),
])
def test_bad_vertex_and_texture_records(tmp_path, line, index, message):
    lines = list(GOOD)
    lines[index] = line
    path = _write(tmp_path, lines)
    with pytest.raises(OBJFileError, match=rf"^path: {re.escape(str(path))}:{index + 1}: "
                       + message):
        load_uv_obj(path)
    with pytest.raises(OBJFileError, match=rf":{index + 1}: "):
        TextureMapper.from_obj(path, 8)


@pytest.mark.parametrize("face, message", [
    ("f 1/1 2/2 4/3", r"vertex index 4 out of range \(only 3 defined so far\)"),
    ("f 1/1 2/2 3/4", r"texture coordinate index 4 out of range"),
    ("f 0/1 2/2 3/3", r"vertex index 0 out of range"),
    ("f -4/1 2/2 3/3", r"vertex index -4 out of range"),
    ("f 1/1 2/2 3/3.5", r"expected an integer texture coordinate index, got '3.5'"),
    ("f a/1 2/2 3/3", r"expected an integer vertex index, got 'a'"),
    ("f 1/1 2/2", r"a face needs at least 3 corners, got 2"),
    ("f 1 2 3", r"face corner '1' has no texture coordinate"),
    ("f 1//1 2//2 3//3", r"face corner '1//1' has no texture coordinate"),
])
def test_bad_faces(tmp_path, face, message):
    path = _write(tmp_path, GOOD[:-1] + [face])
    with pytest.raises(OBJFileError, match=rf"^path: {re.escape(str(path))}:7: " + message):
        load_uv_obj(path)


@pytest.mark.parametrize("extra", ["v 0 0 1 1", "v 0 0 1 0.5 0.5 0.5", "vt 0 1 0",
                                   "vt 1.0000001 0"])
def test_valid_variants_still_load(tmp_path, extra):
    layout = load_uv_obj(_write(tmp_path, [extra] + GOOD if extra.startswith("v ") else
                                GOOD[:3] + [extra] + GOOD[3:]))
    assert layout.faces.shape == (1, 3) and layout.uv.min() >= 0 and layout.uv.max() <= 1


def test_obj_errors_are_value_errors_and_binary_garbage_is_one(tmp_path):
    assert issubclass(OBJFileError, ValueError)
    path = tmp_path / "garbage.obj"
    path.write_bytes(b"\x00\xff\xfe v \x80\x81 f 1/2\n" * 3)
    with pytest.raises(OBJFileError, match=re.escape(f"{path}:1:")):
        load_uv_obj(path)
