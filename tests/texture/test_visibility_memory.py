"""The PyTorch occlusion path's memory does not grow with the image size.

Its temporaries follow the points and faces of a chunk of views, never the image's
pixels (see :mod:`kornia_tpose.texture.visibility`). Measured as the growth of the peak
resident memory (``ru_maxrss``) of a fresh process over one call at a 4K image, after a
warm-up call at a small one, with the native kernel turned off.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from dataclasses import replace

import pytest
import torch
from texture_scenes import camera, two_spheres

import kornia_tpose.kernels.occlusion as occlusion
from kornia_tpose.geometry import screen_vertices_for
from kornia_tpose.texture import UVAtlas, inside_image, texel_occlusion_naive, texel_points

LARGE = (2160, 3840)
# Growth of the peak resident memory allowed for the call at LARGE. Before the PyTorch
# path stopped keeping a table over the points' cells, this scene took about 800 MB.
BOUND_MB = 100

_CHILD = textwrap.dedent(
    """
    import resource, sys
    import torch
    from kornia_tpose.texture import texel_occlusion

    torch.set_num_threads(1)
    texels, screen, faces, tol, size, shrink = torch.load(sys.argv[1])
    small = tuple(s // shrink for s in size)
    scale = torch.tensor([1.0 / shrink, 1.0 / shrink, 1.0], dtype=texels.dtype)
    texel_occlusion(texels * scale, screen * scale, faces, tol, small)  # warm-up
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    out = texel_occlusion(texels, screen, faces, tol, size)
    after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    torch.save(out, sys.argv[2])
    print((after - before) / 1024.0)
    """
)


def _large_scene(batch: int = 4):
    """Two spheres over most of a 4K image, a texel per atlas texel, ``batch`` views."""
    verts, faces, uv, uv_faces = two_spheres(6, 8)
    atlas = UVAtlas.from_arrays(uv, uv_faces, 24, faces=faces)
    _, texel_faces, bary = atlas.texels()
    v = torch.from_numpy(verts).float()[None].expand(batch, -1, -1)
    f = torch.from_numpy(faces)
    cam = camera(3, batch=batch, dtype=torch.float32)
    screen, _ = screen_vertices_for(v, cam, LARGE)
    texels, _ = screen_vertices_for(texel_points(v, f, texel_faces, bary.float()), cam, LARGE)
    # spread over the image's width too (an affine map of the screen: the same scene)
    centre = torch.tensor([(LARGE[1] - 1) / 2, (LARGE[0] - 1) / 2, 0.0])
    stretch = torch.tensor([1.8, 1.8, 1.0])
    screen, texels = ((t - centre) * stretch + centre for t in (screen, texels))
    return texels, screen, f, torch.full((batch,), 1e-3)


def test_pytorch_occlusion_memory_does_not_grow_with_the_image(tmp_path):
    texels, screen, faces, tol = _large_scene()
    # the points inside the image span most of it: a grid over them has ~10^8 cells
    inside = inside_image(texels, LARGE)
    span = [texels[..., k][inside].amax() - texels[..., k][inside].amin() for k in (0, 1)]
    assert span[0] > 0.8 * LARGE[1] and span[1] > 0.8 * LARGE[0]
    scene, result = tmp_path / "scene.pt", tmp_path / "out.pt"
    torch.save((texels, screen, faces, tol, LARGE, 16), scene)
    env = dict(os.environ, KORNIA_TPOSE_NATIVE="0", OMP_NUM_THREADS="1")
    run = subprocess.run([sys.executable, "-c", _CHILD, str(scene), str(result)], env=env,
                         capture_output=True, text=True, timeout=60, check=False)
    assert run.returncode == 0, run.stderr
    growth = float(run.stdout.split()[-1])
    print(f"peak memory growth at {LARGE}: {growth:.1f} MB")
    assert growth < BOUND_MB, f"peak memory grew by {growth:.0f} MB at {LARGE}"
    out = torch.load(result)
    slow = texel_occlusion_naive(texels, screen, faces, tol, LARGE)
    assert slow.any() and not slow.all()
    assert torch.equal(out, slow)
    if occlusion.native_occlusion_available():
        query = inside_image(texels, LARGE)
        assert torch.equal(out, occlusion.native_occlusion(texels, screen, faces, tol, False,
                                                           query))


@pytest.mark.parametrize("perspective", [False, True], ids=["weak", "perspective"])
def test_cell_search_and_face_row_blocks_change_nothing(perspective, monkeypatch):
    """The lookups of a large grid and the blocks of face rows, forced on a small scene."""
    import kornia_tpose.texture.visibility as visibility

    monkeypatch.setenv("KORNIA_TPOSE_NATIVE", "0")
    verts, faces, uv, uv_faces = two_spheres(6, 8)
    atlas = UVAtlas.from_arrays(uv, uv_faces, 24, faces=faces)
    _, texel_faces, bary = atlas.texels()
    v = torch.from_numpy(verts)[None].expand(3, -1, -1)
    f = torch.from_numpy(faces)
    size = (40, 36)
    cam = camera(3, batch=3)
    if perspective:
        cam = cam.to_pinhole(80.0, size)
    screen, _ = screen_vertices_for(v, cam, size)
    texels, _ = screen_vertices_for(texel_points(v, f, texel_faces, bary), cam, size)
    tol = torch.tensor([1e-4, 0.01, 0.03], dtype=torch.float64)
    args = (texels, screen, f, tol, size, perspective)
    whole = visibility.texel_occlusion(*args)
    budget = visibility._CPU_BUDGET
    monkeypatch.setattr(visibility, "_CPU_BUDGET", replace(budget, dense_cells=0))
    searched = visibility.texel_occlusion(*args)  # searches the sorted cells
    monkeypatch.setattr(visibility, "_CPU_BUDGET", replace(budget, dense_cells=0, rows=5))
    blocked = visibility.texel_occlusion(*args)  # and many runs of faces
    monkeypatch.setattr(visibility, "_INT32_LIMIT", 0)  # and int64 indices throughout
    wide = visibility.texel_occlusion(*args)
    slow = texel_occlusion_naive(*args)
    assert slow.any() and not slow.all()
    for out in (whole, searched, blocked, wide):
        assert torch.equal(out, slow)
