"""Smooth Lambert shading against a numpy reference of its documented rule.

``Lighting``: ``n`` is "interpolated from area-weighted vertex normals (smooth
shading)". The existing tests check flat shading face by face and only that smooth
shading gives a gradient; here every pixel is compared with the rule written out.
"""

import numpy as np
import torch

from kornia_tpose.geometry import WeakPerspectiveCamera
from kornia_tpose.render import Lighting, render_mesh

# A fan of four faces about an off-centre apex: faces of very different areas and
# tilts, counter-clockwise seen from the camera (as the quad of test_renderer.py).
FAN = [[-1.0, -1.0, 0.0], [1.0, -1.0, 0.3], [1.0, 1.0, -0.2], [-1.0, 1.0, 0.1],
       [0.55, 0.35, -0.4]]
FAN_FACES = [[0, 3, 4], [3, 2, 4], [2, 1, 4], [1, 0, 4]]


def test_smooth_shading_interpolates_area_weighted_vertex_normals():
    verts = torch.tensor([FAN], dtype=torch.float64)
    faces = torch.tensor(FAN_FACES)
    cam = WeakPerspectiveCamera(torch.full((1,), 0.9, dtype=torch.float64),
                                torch.tensor([[0.05, -0.02]], dtype=torch.float64))
    direction = (0.3, -0.2, -1.0)
    white = torch.ones(4, 3, dtype=torch.float64)
    out = render_mesh(verts, faces, cam, (24, 24), face_colors=white,
                      lighting=Lighting(ambient=0.3, diffuse=0.7, direction=direction))

    # numpy: vertex normal = sum of the adjacent faces' cross products (|cross| = 2 area)
    points = np.array(FAN)
    corners = points[np.array(FAN_FACES)]
    face_normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    vertex_normals = np.zeros_like(points)
    for f, face in enumerate(FAN_FACES):
        for v in face:
            vertex_normals[v] += face_normals[f]
    light = np.array(direction) / np.linalg.norm(direction)
    pix_to_face = out.fragments.pix_to_face[0].numpy()
    bary = out.fragments.bary[0].numpy()
    shade = out.image[0, 0].numpy()
    covered = np.argwhere(pix_to_face >= 0)
    assert len(covered) > 300
    for y, x in covered:
        face = FAN_FACES[pix_to_face[y, x]]
        normal = bary[y, x] @ vertex_normals[face]
        normal /= np.linalg.norm(normal)
        expected = 0.3 + 0.7 * max(0.0, float(normal @ light))
        assert abs(shade[y, x] - expected) < 1e-10, (y, x, shade[y, x], expected)
