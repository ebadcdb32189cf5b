"""Reference checks of the texture layer: visibility by ray casting, sampling by OpenCV.

Both checks draw random cases of the synthetic SMPL-layout body (random body pose
and shape, random global orientation, random weak-perspective or pinhole camera,
random image and texture resolutions) and compare
:func:`kornia_tpose.texture.extract_texture_maps` with an independent
implementation: open3d's ``RaycastingScene`` for the visibility, ``cv2.remap`` for
the colours.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from kornia_tpose.reference.registry import CheckResult, reference_check

__all__ = [
    "random_texture_case",
    "ray_cast_visibility",
    "check_texel_visibility_vs_open3d",
    "check_texture_sampling_vs_cv2_remap",
]

_IMAGE_SIZES = (128, 160, 224, 256)
_TEXTURE_SIZES = (64, 128, 256)


def random_texture_case(
    rng: np.random.Generator, perspective: bool = False, pose_std: float = 0.35
) -> dict:
    """One random case: posed synthetic body, camera, image size and UV atlas.

    Returns a dict with ``vertices (1, N, 3)`` float64, ``faces (F, 3)``, ``camera``
    (a ``WeakPerspectiveCamera`` or, when ``perspective``, its kornia ``PinholeCamera``
    at a focal length of about two image sides), ``image_size`` and ``atlas``.
    """
    from kornia_tpose.body.synthetic import synthetic_smpl, synthetic_uv
    from kornia_tpose.geometry import WeakPerspectiveCamera, axis_angle_to_rotmat
    from kornia_tpose.texture import UVAtlas

    model = synthetic_smpl(dtype=torch.float64)
    uv, uv_faces = synthetic_uv()
    pose = torch.from_numpy(rng.normal(0.0, pose_std, (1, 24, 3)))
    upright = axis_angle_to_rotmat(torch.tensor([[math.pi, 0.0, 0.0]], dtype=torch.float64))
    yaw = axis_angle_to_rotmat(torch.tensor([[0.0, rng.uniform(-math.pi, math.pi), 0.0]]))
    pose[:, 0] = _rotmat_to_axis_angle(upright @ yaw.to(torch.float64))
    betas = torch.from_numpy(rng.normal(0.0, 1.0, (1, 10)))
    out = model(pose=pose, betas=betas)
    size = int(rng.choice(_IMAGE_SIZES))
    tilt = axis_angle_to_rotmat(torch.from_numpy(rng.normal(0.0, 0.2, (1, 3))))
    camera = WeakPerspectiveCamera(
        torch.tensor([rng.uniform(0.7, 1.0)], dtype=torch.float64),
        torch.from_numpy(rng.uniform(-0.15, 0.15, (1, 2))),
        tilt,
    )
    if perspective:
        camera = camera.to_pinhole(float(rng.uniform(1.5, 3.0) * size), (size, size))
    resolution = int(rng.choice(_TEXTURE_SIZES))
    atlas = UVAtlas.from_arrays(uv, uv_faces, resolution, faces=model.faces.numpy())
    return {
        "vertices": out.vertices,
        "faces": model.faces,
        "camera": camera,
        "image_size": (size, size),
        "atlas": atlas,
    }


def _rotmat_to_axis_angle(rotmat: torch.Tensor) -> torch.Tensor:
    from kornia_tpose.geometry import rotmat_to_axis_angle

    return rotmat_to_axis_angle(rotmat)


def ray_cast_visibility(case: dict, texel_world: np.ndarray, offset: float) -> np.ndarray:
    """open3d visibility of texel points: the ray towards the camera hits nothing.

    For a weak-perspective camera the ray runs along ``-z`` of the camera frame; for a
    pinhole camera towards the camera centre (hits beyond the centre do not count).
    Rays start ``offset`` (metres) along their direction to avoid hitting their own
    face.
    """
    import open3d as o3d

    from kornia_tpose.geometry import as_camera

    camera = as_camera(case["camera"])
    verts = camera.camera_frame(case["vertices"])[0].numpy()
    points = camera.camera_frame(torch.from_numpy(texel_world)[None])[0].numpy()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(verts.astype(np.float32)),
        o3d.core.Tensor(case["faces"].numpy().astype(np.uint32)),
    )
    if camera.perspective:
        distance = np.linalg.norm(points, axis=-1)
        direction = -points / distance[:, None]
        limit = distance - offset
    else:
        direction = np.tile([0.0, 0.0, -1.0], (len(points), 1))
        limit = np.full(len(points), np.inf)
    rays = np.concatenate([points + offset * direction, direction], axis=1).astype(np.float32)
    hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    return ~(hit < limit)


@reference_check("texel_visibility_vs_open3d", cases=6, requires=("open3d",))
def check_texel_visibility_vs_open3d(seed: int, cases: int) -> CheckResult:
    """Texel visibility equals open3d ray casting on >= 99% of valid texels per case.

    Every other case uses a pinhole camera. Both sides also require the texel to
    project inside the image (``0 <= u <= W - 1``, ``0 <= v <= H - 1``); no normal
    threshold, erosion or person mask; the default depth tolerance (``1e-4`` of the
    mesh's diagonal), which is also the distance the rays start from their texel. All
    valid texels count, including those the posed synthetic body buries inside
    another of its parts (where its tubes overlap), which both sides must find hidden.
    """
    from kornia_tpose.geometry import as_camera
    from kornia_tpose.texture import extract_texture_maps, texel_points
    from kornia_tpose.texture.visibility import inside_image

    rng = np.random.default_rng(seed)
    worst, details = 1.0, []
    for k in range(cases):
        case = random_texture_case(rng, perspective=bool(k % 2))
        atlas, faces, camera = case["atlas"], case["faces"], case["camera"]
        height, width = case["image_size"]
        images = torch.zeros(1, 1, height, width, dtype=torch.float64)
        maps = extract_texture_maps(images, case["vertices"], faces, camera, atlas)
        flat, texel_faces, texel_bary = atlas.texels()
        ours = maps.visibility.reshape(-1)[flat].bool().numpy()
        points = texel_points(case["vertices"], faces, texel_faces, texel_bary)
        screen = as_camera(camera).to_screen(points, (height, width))
        diagonal = float((points.amax(1) - points.amin(1)).norm())
        ref = ray_cast_visibility(case, points[0].numpy(), 1e-4 * diagonal)
        ref &= inside_image(screen[0], (height, width)).numpy()
        agreement = float((ours == ref).mean())
        worst = min(worst, agreement)
        details.append(
            f"{'pinhole' if k % 2 else 'weak'} {height}px R={atlas.resolution}: "
            f"{agreement:.5f} ({int(ref.sum())} visible of {len(ref)})"
        )
    return CheckResult(
        "texel_visibility_vs_open3d", cases, worst, ">= 0.99", worst >= 0.99,
        metric="min fraction of valid texels agreeing", detail="; ".join(details),
    )


@reference_check("texture_sampling_vs_cv2_remap", cases=6, requires=("cv2",))
def check_texture_sampling_vs_cv2_remap(seed: int, cases: int) -> CheckResult:
    """Texture colours equal ``cv2.remap`` (bilinear, zero border) to 1e-4.

    The images are random float32 in ``[0, 1]``; the remap maps are the texels'
    projected OpenCV pixel coordinates; texels projecting inside the image are
    compared.
    """
    import cv2

    from kornia_tpose.geometry import as_camera
    from kornia_tpose.texture import extract_texture_maps, texel_points
    from kornia_tpose.texture.visibility import inside_image

    rng = np.random.default_rng(seed)
    worst = 0.0
    for k in range(cases):
        case = random_texture_case(rng, perspective=bool(k % 2))
        atlas, faces = case["atlas"], case["faces"]
        camera = as_camera(case["camera"]).to(dtype=torch.float32)
        height, width = case["image_size"]
        picture = rng.uniform(0.0, 1.0, (height, width, 3)).astype(np.float32)
        images = torch.from_numpy(picture).permute(2, 0, 1)[None]
        vertices = case["vertices"].float()
        texture = extract_texture_maps(images, vertices, faces, camera, atlas).texture
        flat, texel_faces, texel_bary = atlas.texels()
        points = texel_points(vertices, faces, texel_faces, texel_bary.float())
        screen = camera.to_screen(points, (height, width))[0]
        inside = inside_image(screen, (height, width))
        count = screen.shape[0]
        rows = -(-count // 1024)
        maps = np.zeros((2, rows * 1024), np.float32)
        maps[:, :count] = screen[:, :2].T.numpy()
        ref = cv2.remap(
            picture, maps[0].reshape(rows, 1024), maps[1].reshape(rows, 1024),
            cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0,
        ).reshape(-1, 3)[:count]
        ours = texture[0].reshape(3, -1)[:, flat].T.numpy()
        error = float(np.abs(ours - ref)[inside.numpy()].max())
        worst = max(worst, error)
    return CheckResult(
        "texture_sampling_vs_cv2_remap", cases, worst, "<= 1e-4", worst <= 1e-4,
        metric="max |A - cv2.remap| over texels inside the image",
    )
