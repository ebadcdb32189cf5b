"""Reference check of the rasterizer: the face-index image against open3d ray casting.

Random cases alternate between the synthetic SMPL-layout body in a random pose and
random unions of trimesh primitives (spheres, boxes, cylinders, capsules: large and
small triangles, interpenetrating parts), seen by a random weak-perspective camera
(orthographic rays along +z from every pixel centre, cast in screen space) or a
random pinhole camera (rays from the camera centre through every pixel centre), at
random resolutions. open3d's ``RaycastingScene`` knows nothing of our code.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from kornia_tpose.reference.registry import CheckResult, reference_check

__all__ = ["random_raster_case", "open3d_face_image", "check_rasterizer_vs_open3d"]

#: A pixel whose faces differ is on a triangle edge when a barycentric coordinate of
#: either face is below this.
EDGE_BARY = 1e-3
DEPTH_RTOL = 1e-4


def _random_shapes(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    parts = []
    for _ in range(int(rng.integers(3, 7))):
        kind = rng.integers(4)
        if kind == 0:
            mesh = trimesh.creation.icosphere(subdivisions=int(rng.integers(1, 4)))
        elif kind == 1:
            mesh = trimesh.creation.box(extents=rng.uniform(0.3, 1.5, 3))
        elif kind == 2:
            mesh = trimesh.creation.cylinder(radius=rng.uniform(0.1, 0.5),
                                             height=rng.uniform(0.5, 2.0),
                                             sections=int(rng.integers(6, 40)))
        else:
            mesh = trimesh.creation.capsule(height=rng.uniform(0.3, 1.5),
                                            radius=rng.uniform(0.1, 0.4))
        mesh.apply_scale(rng.uniform(0.2, 0.6))
        angle = rng.uniform(0, math.pi)
        mesh.apply_transform(trimesh.transformations.rotation_matrix(angle, rng.normal(size=3)))
        mesh.apply_translation(rng.uniform(-0.6, 0.6, 3))
        parts.append(mesh)
    mesh = trimesh.util.concatenate(parts)
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def _random_body(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    from kornia_tpose.body.synthetic import synthetic_smpl

    model = synthetic_smpl(dtype=torch.float64)
    pose = torch.from_numpy(rng.normal(0.0, 0.35, (1, 24, 3)))
    pose[:, 0] = 0.0
    betas = torch.from_numpy(rng.normal(0.0, 1.0, (1, 10)))
    out = model(pose=pose, betas=betas)
    return out.vertices[0].numpy(), model.faces.numpy()


def random_raster_case(rng: np.random.Generator, body: bool, pinhole: bool) -> dict:
    """One random mesh, camera and image size (body frame: y up, facing +z).

    Returns a dict with ``vertices (1, N, 3)`` and ``faces (F, 3)`` tensors (float64,
    int64), ``camera`` (a ``WeakPerspectiveCamera`` or a kornia ``PinholeCamera``) and
    ``image_size (H, W)``.
    """
    from kornia_tpose.geometry import WeakPerspectiveCamera, axis_angle_to_rotmat

    vertices, faces = _random_body(rng) if body else _random_shapes(rng)
    vertices = vertices - vertices.mean(0)
    extent = float(np.abs(vertices).max())
    height, width = (int(s) for s in rng.integers(40, 160, 2))
    upright = axis_angle_to_rotmat(torch.tensor([[math.pi, 0.0, 0.0]], dtype=torch.float64))
    turn = torch.from_numpy(rng.normal(0.0, 0.3 if body else 1.5, (1, 3)))
    turn[0, 1] = rng.uniform(-math.pi, math.pi)
    turn = axis_angle_to_rotmat(turn)
    camera = WeakPerspectiveCamera(
        torch.tensor([rng.uniform(0.6, 1.1) / extent], dtype=torch.float64),
        torch.from_numpy(rng.uniform(-0.3, 0.3, (1, 2))),
        upright @ turn,
    )
    if pinhole:
        camera = camera.to_pinhole(float(rng.uniform(1.0, 3.0) * width), (height, width))
    return {
        "vertices": torch.from_numpy(vertices)[None],
        "faces": torch.from_numpy(faces.astype(np.int64)),
        "camera": camera,
        "image_size": (height, width),
    }


def open3d_face_image(case: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray-cast the case with open3d: face index (``-1`` miss), depth and barycentrics.

    Orthographic (weak-perspective) cases cast +z rays from every pixel centre in screen
    space (``u, v, depth``), from ``z0`` below the nearest vertex, so depth is
    ``z0 + t_hit``; pinhole cases cast rays ``K^-1 (x, y, 1)`` from the camera centre in
    the camera frame, whose ``t_hit`` is the camera z.

    Returns:
        ``faces (H, W)`` int64, ``depth (H, W)`` float64 (``inf`` on misses) and the hit's
        barycentrics ``(H, W, 3)`` w.r.t. the face's vertex order.
    """
    import open3d as o3d

    from kornia_tpose.geometry import as_camera

    height, width = case["image_size"]
    camera, vertices = as_camera(case["camera"]), case["vertices"]
    ys, xs = np.meshgrid(np.arange(height, dtype=np.float64),
                         np.arange(width, dtype=np.float64), indexing="ij")
    if camera.perspective:
        points = camera.camera_frame(vertices)[0].numpy()
        k = case["camera"].intrinsics[0].numpy()  # random_raster_case's kornia camera
        directions = np.stack([(xs - k[0, 2]) / k[0, 0], (ys - k[1, 2]) / k[1, 1],
                               np.ones_like(xs)], -1)
        origins, z0 = np.zeros_like(directions), 0.0
    else:
        points = camera.to_screen(vertices, (height, width))[0].numpy()
        z0 = float(points[:, 2].min()) - 1.0
        origins = np.stack([xs, ys, np.full_like(xs, z0)], -1)
        directions = np.broadcast_to(np.array([0.0, 0.0, 1.0]), origins.shape)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(points.astype(np.float32)),
                        o3d.core.Tensor(case["faces"].numpy().astype(np.uint32)))
    rays = np.concatenate([origins, directions], -1).astype(np.float32)
    hit = scene.cast_rays(o3d.core.Tensor(rays))
    ids = hit["primitive_ids"].numpy().astype(np.int64)
    miss = ids == int(o3d.t.geometry.RaycastingScene.INVALID_ID)
    ids[miss] = -1
    depth = np.where(miss, np.inf, hit["t_hit"].numpy().astype(np.float64) + z0)
    uvs = hit["primitive_uvs"].numpy().astype(np.float64)
    bary = np.stack([1.0 - uvs[..., 0] - uvs[..., 1], uvs[..., 0], uvs[..., 1]], -1)
    return ids, depth, bary


@reference_check("rasterizer_vs_open3d", cases=8, requires=("open3d", "trimesh"))
def check_rasterizer_vs_open3d(seed: int, cases: int) -> CheckResult:
    """``rasterize_mesh``'s face-index image and depth against open3d ray casting.

    Passes when, in every case, the face index agrees on at least 99.5% of the pixels
    that either covers, every disagreement is on a triangle edge (a barycentric
    coordinate of either face below ``EDGE_BARY``) or a depth tie (both depths within
    ``DEPTH_RTOL``), and where the faces agree the depth agrees to ``DEPTH_RTOL``
    relative (measured along the ray: camera z for pinhole cases, ``depth - z0`` for
    orthographic ones).
    """
    from kornia_tpose.geometry import as_camera
    from kornia_tpose.render import rasterize_mesh

    rng = np.random.default_rng(seed)
    worst, unexplained, depth_err, detail = 1.0, 0, 0.0, "every case agrees on every pixel"
    for case_id in range(cases):
        case = random_raster_case(rng, body=case_id % 2 == 0, pinhole=(case_id // 2) % 2 == 1)
        vertices32 = case["vertices"].float()
        camera = as_camera(case["camera"]).to(dtype=torch.float32)
        z0 = 0.0
        if not camera.perspective:
            z0 = float(camera.to_screen(vertices32, case["image_size"])[0, :, 2].min()) - 1.0
        frags = rasterize_mesh(vertices32, case["faces"], camera, case["image_size"])
        ours = frags.pix_to_face[0].numpy()
        ours_z = frags.zbuf[0].double().numpy()
        ours_bary = frags.bary[0].double().numpy()
        ref, ref_z, ref_bary = open3d_face_image(case)
        either = (ours >= 0) | (ref >= 0)
        same = (ours == ref) & either
        fraction = float(same.sum() / max(int(either.sum()), 1))
        both = same & (ours >= 0)
        err = np.abs(ours_z[both] - ref_z[both]) / np.abs(ref_z[both] - z0)
        depth_err = max(depth_err, float(err.max()) if err.size else 0.0)
        differ = either & ~same
        on_edge = (np.where(ours[..., None] >= 0, ours_bary, 1.0).min(-1) < EDGE_BARY) | (
            np.where(ref[..., None] >= 0, ref_bary, 1.0).min(-1) < EDGE_BARY
        )
        with np.errstate(invalid="ignore"):  # inf - inf where neither covers
            tie = np.abs(ours_z - ref_z) <= DEPTH_RTOL * np.abs(ref_z - z0)
        bad = int((differ & ~on_edge & ~tie).sum())
        unexplained += bad
        if fraction < worst:
            worst = fraction
            detail = (f"worst case {case_id}: {int(differ.sum())} of {int(either.sum())} "
                      f"pixels differ, image {case['image_size']}")
    passed = worst >= 0.995 and unexplained == 0 and depth_err <= DEPTH_RTOL
    detail += f"; off-edge disagreements {unexplained}; max depth rel. error {depth_err:.2e}"
    return CheckResult(
        name="rasterizer_vs_open3d",
        cases=cases,
        agreement=worst,
        tolerance=">= 0.995 (edges only), depth <= 1e-4 rel.",
        passed=passed,
        metric="min fraction of covered pixels with the same face",
        detail=detail,
    )
