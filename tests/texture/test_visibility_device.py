"""The occlusion test's PyTorch path on a device: its launches and host waits.

On CUDA every op is a kernel launch and every chunk of views costs a few host waits (the
sizes of data-dependent results), so the chunks there are far larger than the CPU's
cache-sized ones (``visibility._DEVICE_BUDGET``). Counted on the simulated device
(``tests/simulated_device.py``), which takes the device's paths.
"""

from __future__ import annotations

import torch
from texture_scenes import camera, two_spheres

from kornia_tpose.geometry import screen_vertices_for
from kornia_tpose.texture import UVAtlas, texel_occlusion, texel_points
from tests.simulated_device import SimulatedDevice


def test_texel_occlusion_launches_do_not_grow_with_the_batch():
    verts, faces, uv, uv_faces = two_spheres(12, 16)
    _, texel_faces, bary = UVAtlas.from_arrays(uv, uv_faces, 128, faces=faces).texels()
    assert 16 // (2**16 // texel_faces.shape[0]) == 4  # the CPU's chunks: 16 views in 4
    f, size, counts = torch.from_numpy(faces), (224, 224), []
    for batch in (2, 16):
        v = torch.from_numpy(verts)[None].expand(batch, -1, -1)
        cam = camera(batch, batch=batch)
        screen, _ = screen_vertices_for(v, cam, size)
        texels, _ = screen_vertices_for(texel_points(v, f, texel_faces, bary), cam, size)
        args = (texels, screen, f, torch.full((batch,), 0.01, dtype=torch.float64))
        with SimulatedDevice() as sim:
            hidden = texel_occlusion(*(t.to(sim.device) for t in args), size)
            counts.append((sum(sim.ops.values()), sim.synchronisations))
            hidden = hidden.cpu()
        assert 0.2 < hidden.double().mean() < 0.8
        assert torch.equal(hidden, texel_occlusion(*args, size))  # the CPU's result
    assert counts[1] == counts[0]
