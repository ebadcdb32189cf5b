"""load_body: a kind it does not know is refused (never another body), its errors name
its arguments, the commands' errors their options; its result unpacks as before."""

from __future__ import annotations

import importlib.util

import pytest
import torch

from kornia_tpose import cli
from kornia_tpose.body.synthetic import synthetic_smpl
from kornia_tpose.texture.obj import UVLayout, load_uv_obj
from kornia_tpose.training import bodies


@pytest.mark.parametrize("kind", ["smlp", "SMPL", "Synthetic", "", "anny "])
def test_an_unknown_kind_is_refused_naming_kind(kind, tmp_path):
    with pytest.raises(ValueError) as error:
        bodies.load_body(kind, cache=tmp_path)
    assert str(error.value) == (
        f"kind: expected one of ['auto', 'anny', 'synthetic', 'smpl'], got {kind!r}")
    assert not (tmp_path / "synthetic_model").exists()  # nothing was loaded or written


def test_the_result_is_a_named_tuple_that_unpacks_as_before(tmp_path):
    loaded = bodies.load_body("synthetic", cache=tmp_path)
    assert isinstance(loaded, bodies.LoadedBody) and isinstance(loaded, tuple)
    body, layout, name = loaded
    assert (loaded.body, loaded.layout, loaded.name) == (body, layout, name)
    assert name == "synthetic SMPL-layout body" and isinstance(layout, UVLayout)
    # the body is the synthetic SMPL and the layout its .obj's, written in the cache
    want = synthetic_smpl()
    assert torch.equal(body.v_template, want.v_template)
    obj = load_uv_obj(tmp_path / "synthetic_model" / "SYNTHETIC_SMPL_NEUTRAL.obj")
    for field in ("uv", "uv_faces", "faces"):
        assert (getattr(layout, field) == getattr(obj, field)).all(), field
    assert (layout.faces == body.faces.numpy()).all()


def test_load_body_is_importable_where_it_was():
    from kornia_tpose import training
    from kornia_tpose.training.commands import demo, fit

    assert demo.load_body is bodies.load_body
    assert training.load_body is bodies.load_body
    assert training.LoadedBody is bodies.LoadedBody
    assert fit.load_body is bodies.load_body


def test_smpl_loads_the_files_it_is_given(synthetic_paths):
    loaded = bodies.load_body("smpl", synthetic_paths.pkl, synthetic_paths.obj)
    assert isinstance(loaded, bodies.LoadedBody)
    body, layout, name = loaded
    assert name == f"SMPL ({synthetic_paths.pkl.name})"
    assert torch.equal(body.v_template, synthetic_smpl().v_template)
    assert (layout.uv == load_uv_obj(synthetic_paths.obj).uv).all()


@pytest.mark.parametrize("argument", ["smpl_path", "uv_obj"])
@pytest.mark.parametrize("case", ["none", "missing", "folder", "not one"])
def test_smpl_errors_name_the_argument_not_an_option(synthetic_paths, tmp_path, argument,
                                                      case):
    given = {"smpl_path": synthetic_paths.pkl, "uv_obj": synthetic_paths.obj}
    wrong = {"none": None, "missing": tmp_path / "nowhere", "folder": tmp_path,
             "not one": tmp_path / "notes.txt"}[case]
    (tmp_path / "notes.txt").write_text("no model, no faces\n")
    given[argument] = wrong
    kinds = {"none": ValueError, "missing": FileNotFoundError, "folder": IsADirectoryError,
             "not one": ValueError}
    with pytest.raises(kinds[case]) as error:
        bodies.load_body("smpl", **given)
    message = str(error.value)
    assert message.startswith(f"{argument}: "), message
    assert "--" not in message  # no command-line option in a library error
    if wrong is not None:
        assert str(wrong) in message


def test_a_refused_pickle_names_the_argument_and_the_option(synthetic_paths, tmp_path):
    """A pickle of something else than arrays (a function here) is refused, named."""
    import os
    import pickle

    from kornia_tpose.training.commands.demo import body_options

    unsafe = tmp_path / "unsafe.pkl"
    unsafe.write_bytes(pickle.dumps(os.getcwd))
    with pytest.raises(pickle.UnpicklingError, match=f"^smpl_path: {unsafe}: refusing"):
        bodies.load_body("smpl", smpl_path=unsafe, uv_obj=synthetic_paths.obj)
    with pytest.raises(ValueError, match=f"^--smpl-path: {unsafe}: refusing"), body_options():
        bodies.load_body("smpl", smpl_path=unsafe, uv_obj=synthetic_paths.obj)


@pytest.mark.parametrize("kind", ["synthetic", "auto", "anny"])
@pytest.mark.parametrize("argument", ["smpl_path", "uv_obj"])
def test_a_model_file_for_another_kind_is_refused(synthetic_paths, tmp_path, kind, argument):
    """It would not be read: the body would silently not be the file's."""
    with pytest.raises(ValueError, match=f"^{argument}: a file is read only for the SMPL "
                                         f"body .*for the body '{kind}': ask for 'smpl'"):
        bodies.load_body(kind, cache=tmp_path, **{argument: synthetic_paths.pkl})


@pytest.fixture
def no_anny(monkeypatch):
    """kornia_tpose.body.anny is not installed."""
    real = importlib.util.find_spec

    def find_spec(name, *args, **kwargs):
        return None if name == "kornia_tpose.body.anny" else real(name, *args, **kwargs)

    monkeypatch.setattr(importlib.util, "find_spec", find_spec)


def test_anny_unavailable_names_kind(no_anny, tmp_path):
    with pytest.raises(ImportError, match="^kind: 'anny' needs kornia_tpose.body.anny"):
        bodies.load_body("anny", cache=tmp_path)
    assert bodies.load_body("auto", cache=tmp_path).name == "synthetic SMPL-layout body"


# ------------------------------------------------------------ the commands name their options
def test_body_options_map_the_arguments_to_the_options(synthetic_paths, no_anny, tmp_path):
    from kornia_tpose.training.commands.demo import BODY_OPTIONS, body_options

    assert BODY_OPTIONS == {"kind": "--body", "smpl_path": "--smpl-path",
                            "uv_obj": "--uv-obj"}
    for kwargs, start in [
        ({"kind": "smlp"}, "--body: expected one of"),
        ({"kind": "smpl", "smpl_path": None, "uv_obj": synthetic_paths.obj},
         "--smpl-path: expected an SMPL model file"),
        ({"kind": "smpl", "smpl_path": synthetic_paths.obj, "uv_obj": synthetic_paths.obj},
         "--smpl-path: "),  # an .obj is no model file
        ({"kind": "smpl", "smpl_path": synthetic_paths.pkl, "uv_obj": tmp_path / "no.obj"},
         "--uv-obj: expected the UV layout"),
        ({"kind": "synthetic", "uv_obj": synthetic_paths.obj}, "--uv-obj: a file is read"),
    ]:
        with pytest.raises(ValueError) as error, body_options():
            bodies.load_body(cache=tmp_path, **kwargs)
        assert str(error.value).startswith(start), (kwargs, str(error.value))
    with pytest.raises(ImportError, match="^--body: 'anny' needs"), body_options():
        bodies.load_body("anny", cache=tmp_path)


def test_a_uv_map_of_another_mesh_is_refused_naming_the_option(synthetic_paths, tmp_path):
    # a UV .obj whose faces are not the model's was refused later by the mapper,
    # naming "faces", an argument the user never passed
    from kornia_tpose.training.commands.demo import body_options

    lines = synthetic_paths.obj.read_text().splitlines()
    faces = [i for i, line in enumerate(lines) if line.startswith("f ")]
    fewer = tmp_path / "fewer.obj"  # one face left out
    fewer.write_text("\n".join(ln for i, ln in enumerate(lines) if i != faces[-1]) + "\n")
    swapped = tmp_path / "swapped.obj"  # two faces in the other order
    order = list(lines)
    order[faces[0]], order[faces[1]] = lines[faces[1]], lines[faces[0]]
    swapped.write_text("\n".join(order) + "\n")
    for obj, differ in ((fewer, f"{len(faces) - 1} faces for the model's {len(faces)}"),
                        (swapped, "the model's number of faces, but other faces or another "
                                  "order")):
        with pytest.raises(ValueError) as error, body_options():
            bodies.load_body("smpl", smpl_path=synthetic_paths.pkl, uv_obj=obj)
        message = str(error.value)
        assert message.startswith(f"--uv-obj: expected the UV layout of the SMPL model "
                                  f"{synthetic_paths.pkl.name}"), message
        assert f"got {obj.name} with {differ}" in message, message


def _error_line(err: str, command: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.startswith(f"kornia-tpose {command}: error")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_fit_names_the_option_of_a_file_that_is_no_model(data, synthetic_paths, tmp_path,
                                                         capsys, monkeypatch):
    monkeypatch.setenv("KORNIA_TPOSE_CACHE", str(tmp_path / "cache"))
    status = cli.main(["fit", str(data), "--out", str(tmp_path / "out"), "--body", "smpl",
                       "--smpl-path", str(synthetic_paths.obj), "--uv-obj",
                       str(synthetic_paths.obj), "--steps", "1", "--size", "16"])
    assert status == 2
    line = _error_line(capsys.readouterr().err, "fit")
    assert line.startswith("kornia-tpose fit: error: --smpl-path: "), line
    assert "smpl_path" not in line
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("command", ["fit", "demo"])
def test_the_commands_refuse_a_model_file_for_another_body(command, data, synthetic_paths,
                                                          tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("KORNIA_TPOSE_CACHE", str(tmp_path / "cache"))
    head = ["fit", str(data)] if command == "fit" else ["demo", "--quick"]
    status = cli.main([*head, "--out", str(tmp_path / "out"), "--body", "synthetic",
                       "--smpl-path", str(synthetic_paths.pkl), "--steps", "1"])
    assert status == 2
    line = _error_line(capsys.readouterr().err, command)
    assert line.startswith(f"kornia-tpose {command}: error: --smpl-path: a file is read "
                           "only for the SMPL body ('smpl'), got "), line
    assert not (tmp_path / "out").exists()


def test_train_names_the_option_of_a_file_that_is_no_model(synthetic_paths, tmp_path, capsys,
                                                           monkeypatch):
    monkeypatch.setenv("KORNIA_TPOSE_CACHE", str(tmp_path / "cache"))
    status = cli.main(["train", "--out", str(tmp_path / "out"), "--body", "smpl",
                       "--smpl-path", str(synthetic_paths.obj), "--uv-obj",
                       str(synthetic_paths.obj), "--steps", "1"])
    assert status == 2
    line = _error_line(capsys.readouterr().err, "train")
    assert line.startswith("kornia-tpose train: error: --smpl-path: "), line
    assert "smpl_path" not in line


def test_the_cli_offers_the_kinds_load_body_knows():
    # the CLI spells them out (importing the bodies would slow every command's start)
    parser = cli.build_parser()
    actions = [a for p in parser._subparsers._group_actions[0].choices.values()
               for a in p._actions if "--body" in a.option_strings]
    assert actions and all(tuple(a.choices) == bodies.BODY_KINDS for a in actions)
