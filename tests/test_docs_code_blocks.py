"""Every ``.. code-block:: python`` of the documentation pages runs as a user would copy it.

Each page's blocks run in order in one namespace, in an empty temporary folder that a
per-page setup fills with what a user of the page has (never with the names a block
uses): SMPL files in the official layout under the names the page loads (the
synthetic body's arrays; SMPL's own files are licensed), the UV ``.obj`` of the mesh,
the folder of a ``kornia-tpose train`` run. ``docs/tutorial.rst`` is run by
``tests/training/test_tutorial.py``; ``>>>`` examples (``.. code-block:: pycon``) by
pytest's doctest of the pages. A page or a block that :data:`PAGES` does not list
fails :func:`test_every_python_block_is_known`: a new block is run, never skipped.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse
import torch

DOCS = Path(__file__).resolve().parents[1] / "docs"
#: Run by tests/training/test_tutorial.py (with the printed output after each block).
NOT_HERE = {"tutorial.rst"}

_DIRECTIVE = re.compile(r"^(?P<indent>[ \t]*)\.\. code-block::[ \t]*(?P<lang>\S+)[ \t]*$")


@dataclass(frozen=True)
class Block:
    """One code block of a page: the line of its directive and its dedented code."""

    line: int
    code: str


def code_blocks(text: str, language: str = "python") -> list[Block]:
    """The ``.. code-block:: language`` blocks of ``text``, at any indentation.

    The directive's options (``:caption:``, ...) are skipped; the block is the indented
    text after them, up to the first non-blank line indented no deeper than the
    directive.
    """
    lines = text.splitlines()
    blocks = []
    i = 0
    while i < len(lines):
        match = _DIRECTIVE.match(lines[i])
        i += 1
        if match is None or match["lang"] != language:
            continue
        start, depth = i, len(match["indent"])

        def inside(line: str, depth: int = depth) -> bool:
            return not line.strip() or len(line) - len(line.lstrip()) > depth

        while i < len(lines) and lines[i].strip().startswith(":") and inside(lines[i]):
            i += 1  # an option
        body = []
        while i < len(lines) and inside(lines[i]):
            body.append(lines[i])
            i += 1
        code = "\n".join(body)
        indents = [len(b) - len(b.lstrip()) for b in body if b.strip()]
        dedent = min(indents, default=0)
        code = "\n".join(b[dedent:] for b in body).strip("\n") + "\n"
        blocks.append(Block(start, code))
    return blocks


def test_code_blocks_finds_indented_blocks_with_options():
    text = (".. code-block:: python\n\n    a = 1\n\n    b = 2\nprose\n\n"
            "* item\n\n   .. code-block:: python\n      :caption: x\n\n      c = 3\n"
            "   more prose\n\n.. code-block:: text\n\n    not python\n")
    blocks = code_blocks(text)
    assert [b.code for b in blocks] == ["a = 1\n\nb = 2\n", "c = 3\n"]
    assert [b.line for b in blocks] == [1, 10]


# --- what a user of each page has -------------------------------------------------


def _smpl_arrays_with_smpl_vertex_count(gender: str) -> dict[str, object]:
    """The synthetic body's arrays with SMPL's 6890 vertices (the last ones unused).

    SMPL's own vertex indices (``SMPL_VERTEX_IDS``, up to 6787) need a mesh of SMPL's
    size: the synthetic mesh's 5312 vertices are padded with copies of vertex 0
    that no face uses and no joint regresses from.
    """
    from kornia_tpose.body.synthetic import synthetic_smpl_arrays

    arrays = dict(synthetic_smpl_arrays(gender))
    n = arrays["v_template"].shape[0]
    pad = np.zeros(6890 - n, dtype=np.int64)
    for key in ("v_template", "shapedirs", "posedirs", "weights"):
        arrays[key] = np.concatenate([arrays[key], arrays[key][pad]])
    regressor = arrays["J_regressor"]
    arrays["J_regressor"] = scipy.sparse.hstack(
        [regressor, scipy.sparse.csc_matrix((regressor.shape[0], len(pad)))], format="csc")
    return arrays


def _write_smpl(path: Path, gender: str = "neutral", smpl_size: bool = False) -> None:
    """An SMPL ``.pkl`` in the official layout (the synthetic body) at ``path``."""
    from kornia_tpose.body.official_pkl import official_pkl_bytes
    from kornia_tpose.body.synthetic import synthetic_smpl_arrays

    arrays = (_smpl_arrays_with_smpl_vertex_count(gender) if smpl_size
              else synthetic_smpl_arrays(gender))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(official_pkl_bytes(arrays))


def _write_uv_obj(path: Path) -> None:
    """The UV ``.obj`` of the synthetic mesh (the files' body) at ``path``."""
    from kornia_tpose.body.synthetic import write_synthetic_model

    with tempfile.TemporaryDirectory() as scratch:
        path.write_bytes(write_synthetic_model(scratch).obj.read_bytes())


def _setup_body_models(folder: Path, namespace: dict) -> None:
    # "SMPL_NEUTRAL.pkl", "smpl_uv.obj" and smplx's models/smpl/SMPL_MALE.pkl
    _write_smpl(folder / "SMPL_NEUTRAL.pkl")
    _write_uv_obj(folder / "smpl_uv.obj")
    _write_smpl(folder / "models" / "smpl" / "SMPL_MALE.pkl", "male")


def _setup_api_body(folder: Path, namespace: dict) -> None:
    # the page's claims are SMPL's sizes (6890 vertices) and its smplx block takes
    # SMPL's vertex indices: files of SMPL's vertex count
    _write_smpl(folder / "SMPL_NEUTRAL.pkl", smpl_size=True)
    _write_smpl(folder / "models" / "smpl" / "SMPL_FEMALE.pkl", "female", smpl_size=True)


def _setup_texture(folder: Path, namespace: dict) -> None:
    _write_uv_obj(folder / "body.obj")  # the synthetic body's mesh, as the page says


def _setup_training(folder: Path, namespace: dict) -> None:
    """The tutorial's names (the page continues it) and a ``kornia-tpose train`` run.

    The run is the command's defaults (``--body auto``, ``--regressor keypoints``,
    ``--seed 0``), as small as it goes: one update on 8-pixel images.
    """
    from kornia_tpose.cli import main

    tutorial = DOCS / "tutorial.rst"
    with contextlib.redirect_stdout(io.StringIO()):
        for block in code_blocks(tutorial.read_text()):
            exec(compile(block.code, str(tutorial), "exec"), namespace)
        status = main(["train", "--out", str(folder / "my_run"), "--subjects", "1",
                       "--image-size", "8", "--groups-per-batch", "1", "--steps", "1"])
    assert status == 0
    assert (folder / "my_run" / "checkpoints" / "last.ckpt").is_file()


# --- what each block claims -------------------------------------------------------


def _interface(ns):
    out, body = ns["out"], ns["body"]
    assert out.vertices.shape == (2, body.num_vertices, 3)
    assert out.joints.shape == (2, 24, 3)
    assert body.faces.shape[1] == 3 and body.lbs_weights.shape == (body.num_vertices, 24)


def _load_body_smpl(ns):
    from kornia_tpose.texture import TextureMapper

    assert ns["name"] == "SMPL (SMPL_NEUTRAL.pkl)"
    assert isinstance(ns["mapper"], TextureMapper)


def _smpl_files(ns):
    assert ns["smpl"].num_joints == 24 and ns["smpl"].num_betas == 10


def _anny(ns):
    from kornia_tpose.body.anny import AnnyBody

    assert isinstance(ns["body"], AnnyBody)
    assert ns["out"].vertices.shape == (1, 13718, 3)  # the page: 13718 vertices
    assert ns["body"].faces.shape == (27420, 3)  # and 27420 triangles


def _smpl_layer(ns):
    out = ns["out"]
    assert out.vertices.shape == (8, 6890, 3) and out.joints.shape == (8, 24, 3)
    assert out.canonical_vertices.shape == (8, 6890, 3)


def _smplx(ns):
    b = ns["B"]
    assert ns["out"].joints.shape == (b, 45, 3)
    assert ns["coco"].shape == (b, 17, 3) and ns["openpose"].shape == (b, 25, 3)
    # the rotation-matrix call is the axis-angle one with the same rotations
    from kornia_tpose.geometry import axis_angle_to_rotmat

    smpl, betas = ns["smpl"], ns["betas"]
    go, bp = ns["go"], ns["bp"]
    rotmat = axis_angle_to_rotmat(torch.cat([go, bp], 1).reshape(b, 24, 3))
    by_rotmat = smpl(global_orient=rotmat[:, :1], body_pose=rotmat[:, 1:], betas=betas,
                     pose_type="rotmat")
    by_axis_angle = smpl(global_orient=go, body_pose=bp, betas=betas)
    torch.testing.assert_close(by_rotmat.joints, by_axis_angle.joints)


def _camera(ns):
    b, n, (h, w) = ns["B"], ns["N"], (ns["H"], ns["W"])
    cam, points = ns["cam"], ns["points"]
    assert cam.camera_frame(points).shape == (b, n, 3)
    assert cam.to_screen(points, (h, w)).shape == (b, n, 3)
    assert cam.perspective is True
    assert cam.project(points).shape == (b, n, 2)
    pixels = cam.project_pixels(points, (h, w))
    assert pixels.shape == (b, n, 2)
    # OpenCV pixels of the page's camera, written out: f X / Z + c
    x = points + torch.tensor([0.0, 0.0, 3.0])
    expected = torch.stack([500 * x[..., 0] / x[..., 2] + 320,
                            500 * x[..., 1] / x[..., 2] + 240], -1)
    torch.testing.assert_close(pixels, expected)


def _run_checks(ns, printed):
    results = ns["results"]
    assert [r.name for r in results] == ["camera_vs_opencv", "rotations_vs_scipy"]
    for result, package in zip(results, ("cv2", "scipy"), strict=True):
        present = importlib.util.find_spec(package) is not None
        assert result.verdict == ("PASS" if present else "SKIP"), result
        assert result.name in printed  # the table printed


def _own_check(ns, printed):
    assert printed.strip() == "PASS"  # the comment's
    assert ns["result"].name == "my_axis_angle_vs_scipy" and ns["result"].agreement < 1e-12


def _render(ns):
    frags, out = ns["frags"], ns["out"]
    assert frags.pix_to_face.shape == (2, 224, 224) and frags.pix_to_face.dtype == torch.int64
    assert frags.bary.shape == (2, 224, 224, 3) and frags.zbuf.shape == (2, 224, 224)
    background = frags.pix_to_face == -1
    assert background.any() and (~background).any()  # the body is in the image
    assert torch.isinf(frags.zbuf[background]).all() and (frags.zbuf[background] > 0).all()
    assert out.image.shape == (2, 3, 224, 224) and out.part_labels.shape[-2:] == (224, 224)
    assert torch.equal(out.mask.reshape(2, 224, 224) > 0, ~background)


def _texture(ns):
    maps = ns["maps"]
    assert maps.texture.shape == (2, 3, 128, 128)
    assert maps.visibility.shape == (2, 1, 128, 128)
    assert set(maps.visibility.unique().tolist()) == {0.0, 1.0}
    assert not maps.visibility.requires_grad


def _one_device(ns):
    assert ns["trainer"].global_step >= 1


def _inference(ns):
    params, body = ns["params"], ns["body"]
    assert params.betas.shape == (1, body.num_betas) and params.camera_vector.shape == (1, 3)
    assert params.pose.shape[:2] == (1, 24)
    assert not ns["module"].training


def _resume_module(ns):
    trained, loaded = ns["trainer"].lightning_module, ns["module"]
    assert loaded is not trained and loaded.discriminator is None
    saved = trained.regressor.state_dict()
    assert saved.keys() == loaded.regressor.state_dict().keys()
    for key, value in loaded.regressor.state_dict().items():
        assert torch.equal(value, saved[key]), key


def _train_run_module(ns):
    assert ns["module"].discriminator is not None


# --- the pages and their blocks ---------------------------------------------------


@dataclass(frozen=True)
class Expect:
    """One block: text it contains (which block it is), substitutions, what it claims.

    ``replace`` pairs are made in the block before it runs (each must occur): a
    10 000-step run becomes one step, 4 GPUs one CPU process. ``check`` takes the
    namespace (and, when it takes two arguments, what the block printed).
    """

    contains: str
    check: object = None
    replace: tuple[tuple[str, str], ...] = ()
    anny: bool = False


@dataclass(frozen=True)
class Page:
    """The blocks of one page, in order, and the setup of its folder."""

    blocks: tuple[Expect, ...]
    setup: object = None
    slow: bool = False


_ONE_STEP = ("10_000", "1")

PAGES = {
    "body_models.rst": Page(setup=_setup_body_models, blocks=(
        Expect("out = body(pose=pose, betas=betas, transl=transl", _interface),
        Expect('load_body("smpl", smpl_path="SMPL_NEUTRAL.pkl"', _load_body_smpl),
        Expect('SMPL.from_folder("models", "male")', _smpl_files),
        Expect("body = anny_body()", _anny, anny=True),
    )),
    "training.rst": Page(setup=_setup_training, slow=True, blocks=(
        Expect("trainer.fit(module, datamodule=data)", _one_device,
               replace=(('accelerator="auto"', 'accelerator="cpu"'), _ONE_STEP,
                        ("num_workers=4", "num_workers=0"))),
        Expect('strategy="ddp"', _one_device,
               replace=(('accelerator="gpu"', 'accelerator="cpu"'), ("devices=4", "devices=1"),
                        _ONE_STEP)),
        Expect("load_for_inference(", _inference),
        Expect('trainer.save_checkpoint("last.ckpt")', _resume_module),
        Expect("make_real_poses(body, seed=0)", _train_run_module),
    )),
    "api/body.rst": Page(setup=_setup_api_body, blocks=(
        Expect('SMPL.from_file("SMPL_NEUTRAL.pkl")', _smpl_layer),
        Expect("vertex_joints=SMPL_VERTEX_IDS", _smplx),
    )),
    "api/geometry.rst": Page(blocks=(Expect("as_camera(pinhole)", _camera),)),
    "api/reference.rst": Page(blocks=(
        Expect('run_checks(["camera_vs_opencv", "rotations_vs_scipy"]', _run_checks),
        Expect("@reference_check(", _own_check),
    )),
    "api/render.rst": Page(blocks=(Expect("render_mesh(", _render),)),
    "api/texture.rst": Page(setup=_setup_texture, blocks=(
        Expect('TextureMapper.from_obj("body.obj"', _texture),)),
}


def _pages_with_python_blocks() -> dict[str, list[Block]]:
    found = {}
    for path in sorted(DOCS.rglob("*.rst")):
        name = path.relative_to(DOCS).as_posix()
        if name in NOT_HERE or name.startswith("_build/"):
            continue
        blocks = code_blocks(path.read_text())
        if blocks:
            found[name] = blocks
    return found


def test_every_python_block_is_known():
    found = _pages_with_python_blocks()
    assert sorted(found) == sorted(PAGES), "a page's python blocks are not set up here"
    for name, blocks in found.items():
        expected = PAGES[name].blocks
        assert len(blocks) == len(expected), (name, [b.line for b in blocks])
        for block, expect in zip(blocks, expected, strict=True):
            assert expect.contains in block.code, (name, block.line, expect.contains)


def _anny_usable(request: pytest.FixtureRequest) -> bool:
    try:
        request.getfixturevalue("anny_cache")  # skips without anny; converts once
    except pytest.skip.Exception:
        return False
    return True


def _page_params():
    for name, page in PAGES.items():
        marks = [pytest.mark.slow] if page.slow else []
        if any(e.anny for e in page.blocks):
            marks.append(pytest.mark.anny)
        yield pytest.param(name, id=name, marks=marks)


@pytest.mark.parametrize("name", list(_page_params()))
def test_page_code_blocks_run_in_order(name, tmp_path, monkeypatch, request):
    page = PAGES[name]
    path = DOCS / name
    blocks = code_blocks(path.read_text())
    assert len(blocks) == len(page.blocks)  # test_every_python_block_is_known says which
    folder = tmp_path / "work"
    folder.mkdir()
    monkeypatch.chdir(folder)
    # a reference check a page registers stays on the page
    from kornia_tpose.reference import registry

    registry.registered_checks()  # the library's own, before the page's
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    # before the environment is saved: the fixture sets KORNIA_TPOSE_CACHE for the session
    anny = any(e.anny for e in page.blocks) and _anny_usable(request)
    namespace: dict = {"__name__": "__main__"}
    with _leaves_no_process_group_or_environment():
        skipped = _run_page(name, page, blocks, folder, namespace, anny)
    if skipped:
        pytest.skip(f"{name}: the blocks at lines {skipped} need anny and its cache")


@contextlib.contextmanager
def _leaves_no_process_group_or_environment():
    """Undo what a DDP block leaves: Lightning's process group and its variables."""
    import torch.distributed as dist

    def initialized():
        return dist.is_available() and dist.is_initialized()

    before, environment = initialized(), dict(os.environ)
    try:
        yield
    finally:
        if initialized() and not before:
            dist.destroy_process_group()
        os.environ.clear()
        os.environ.update(environment)


def _run_page(name, page, blocks, folder, namespace, anny) -> list[int]:
    """Set the page's folder up and run its blocks; the lines of the blocks skipped."""
    if page.setup is not None:
        page.setup(folder, namespace)
    skipped = []
    for block, expect in zip(blocks, page.blocks, strict=True):
        if expect.anny and not anny:
            skipped.append(block.line)
            continue
        code = block.code
        for old, new in expect.replace:
            assert old in code, (name, block.line, old)
            code = code.replace(old, new)
        buffer = io.StringIO()
        with contextlib.redirect_stdout(buffer):
            exec(compile(code, f"{DOCS / name}:{block.line}", "exec"), namespace)
        if expect.check is not None:
            if expect.check.__code__.co_argcount == 2:
                expect.check(namespace, buffer.getvalue())
            else:
                expect.check(namespace)
    return skipped
