"""Small UV-mapped meshes for the texture tests (built here, independent of the library)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def uv_sphere(n_lat: int = 8, n_lon: int = 12, radius: float = 1.0):
    """A closed UV sphere with a longitude seam and per-triangle pole UVs.

    Returns ``vertices (N, 3)``, ``faces (F, 3)`` (counter-clockwise seen from outside),
    ``uv (T, 2)`` and ``uv_faces (F, 3)`` with ``T > N`` (the seam column is duplicated
    and each pole triangle has its own pole texture coordinate).
    """
    verts = [[0.0, radius, 0.0]]
    for i in range(1, n_lat):
        theta = np.pi * i / n_lat
        for j in range(n_lon):
            phi = 2 * np.pi * j / n_lon
            verts.append(
                [radius * np.sin(theta) * np.cos(phi), radius * np.cos(theta),
                 -radius * np.sin(theta) * np.sin(phi)]
            )
    verts.append([0.0, -radius, 0.0])
    verts = np.asarray(verts)
    south = len(verts) - 1

    def vid(i: int, j: int) -> int:
        if i == 0:
            return 0
        if i == n_lat:
            return south
        return 1 + (i - 1) * n_lon + (j % n_lon)

    uv = [[j / n_lon, 1 - i / n_lat] for i in range(1, n_lat) for j in range(n_lon + 1)]
    uv_pole_n = len(uv)
    uv += [[(j + 0.5) / n_lon, 1.0] for j in range(n_lon)]
    uv_pole_s = len(uv)
    uv += [[(j + 0.5) / n_lon, 0.0] for j in range(n_lon)]
    uv = np.asarray(uv)

    def tid(i: int, j: int) -> int:
        if i == 0:
            return uv_pole_n + j
        if i == n_lat:
            return uv_pole_s + j
        return (i - 1) * (n_lon + 1) + j

    faces, uv_faces = [], []
    for i in range(n_lat):
        for j in range(n_lon):
            quad = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)]
            for tri in ([quad[0], quad[1], quad[2]], [quad[0], quad[2], quad[3]]):
                if i == 0 and tri[0] == quad[0] and tri[2] == quad[3]:
                    continue
                if i == n_lat - 1 and tri[1] == quad[1] and tri[2] == quad[2]:
                    continue
                faces.append([vid(a, b) for a, b in tri])
                uv_faces.append([tid(a, b if a not in (0, n_lat) else j) for a, b in tri])
    faces, uv_faces = np.asarray(faces), np.asarray(uv_faces)
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    outward = (np.cross(b - a, c - a) * (a + b + c)).sum(-1) > 0
    if not outward.all():
        raise AssertionError("uv_sphere: faces are not all counter-clockwise from outside")
    return verts, faces, uv, uv_faces


def write_obj(path: Path, vertices, uv, faces, uv_faces) -> Path:
    """Write a ``v``/``vt``/``f v/vt`` OBJ file (1-based indices)."""
    lines = [f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in vertices]
    lines += [f"vt {u:.17g} {v:.17g}" for u, v in uv]
    lines += [
        "f " + " ".join(f"{a + 1}/{t + 1}" for a, t in zip(f, tf)) for f, tf in zip(faces, uv_faces)
    ]
    path.write_text("\n".join(lines) + "\n")
    return path
