"""The synthetic benchmark: textured people in motion, rendered with the project's renderer.

No real dataset can be downloaded, so the project generates one. Each subject has
its own shape and clothing texture
(:func:`~kornia_tpose.training.synthetic.clothing.clothing_texture`) and performs short
clips of procedural motion (:mod:`~kornia_tpose.training.synthetic.motion`), turning as
it goes; each frame is seen by ``views`` calibrated weak-perspective cameras placed
around it. Every image comes with 2D keypoints (noisy, optionally dropped), 3D ground
truth, a person mask and group ids (the clip for monocular use, the instant for
multi-view use). The images are :func:`~kornia_tpose.render.renderer.render_mesh`'s,
with flat Lambert shading. Background clutter, lighting changes between frames and
occluders are options.

The result is deterministic by the configuration (seed included) and cached on disk
(``~/.cache/kornia_tpose/synthetic/<hash>.pt``, or ``$KORNIA_TPOSE_CACHE``). A cache
file is written through a temporary file of its own (unique per process) renamed into
place, so processes filling the cache at once never mix their bytes; a cache file that
cannot be read (truncated by a full disk or a killed run, or not a benchmark) is
reported with a warning naming it and generated again.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import warnings
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from kornia_tpose.core.check import check_choice, check_nonnegative, is_index
from kornia_tpose.core.files import atomic_write
from kornia_tpose.geometry.camera import WeakPerspectiveCamera
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat, rotmat_to_axis_angle
from kornia_tpose.render.renderer import Lighting, render_mesh
from kornia_tpose.texture.atlas import UVAtlas
from kornia_tpose.texture.obj import UVLayout
from kornia_tpose.training.data.dataset import PoseSample
from kornia_tpose.training.synthetic.clothing import clothing_texture
from kornia_tpose.training.synthetic.motion import generate_clip

__all__ = [
    "SyntheticConfig",
    "SyntheticBenchmark",
    "make_synthetic_benchmark",
    "default_cache_dir",
]


@dataclass(frozen=True)
class SyntheticConfig:
    """What :func:`make_synthetic_benchmark` generates.

    Attributes:
        train_subjects: subjects of the training split.
        test_subjects: held-out subjects (the test split).
        clips_per_subject: clips per subject.
        frames_per_clip: frames per clip.
        views: calibrated cameras per frame, evenly spaced around the person.
        image_size: side of the square images (pixels).
        texture_resolution: side of each subject's texture map.
        background: ``"plain"`` (one colour per clip) or ``"clutter"`` (coloured
            rectangles on a gradient).
        ambient: the ambient share of the (flat, per-face) Lambert shading (1 is a
            constant appearance; lower makes a surface point's shade change as the person turns).
        lighting_change: largest relative change of the light's intensity between
            frames (0 keeps it constant within a clip).
        occluders: probability that an image gets an occluding rectangle (removed
            from the person mask).
        keypoint_noise: standard deviation of the keypoint noise (pixels).
        keypoint_dropout: probability that a keypoint is missing (confidence 0).
        turn: largest yaw change between consecutive frames (radians).
        beta_std: standard deviation of the subjects' shape coefficients.
        seed: the random seed of everything.

    Raises:
        ValueError: naming the field, on counts that are not ints (at least one
            subject, clip, frame and view; images of 8 pixels or more), shares and
            probabilities outside ``[0, 1]`` (``lighting_change`` in ``[0, 1)``), a
            negative or non-finite noise, turn or shape spread, or an unknown
            background.
    """

    train_subjects: int = 8
    test_subjects: int = 2
    clips_per_subject: int = 4
    frames_per_clip: int = 5
    views: int = 1
    image_size: int = 64
    texture_resolution: int = 128
    background: str = "plain"
    ambient: float = 0.75
    lighting_change: float = 0.0
    occluders: float = 0.0
    keypoint_noise: float = 1.0
    keypoint_dropout: float = 0.0
    turn: float = 0.35
    beta_std: float = 0.8
    seed: int = 0

    def __post_init__(self) -> None:
        counts = {"train_subjects": 0, "test_subjects": 0, "clips_per_subject": 1,
                  "frames_per_clip": 1, "views": 1, "image_size": 8, "texture_resolution": 2,
                  "seed": 0}
        for name, low in counts.items():
            value = getattr(self, name)
            if not is_index(value) or value < low:
                raise ValueError(f"{name}: expected an int >= {low}"
                                 + (" (the side of the square images)" if name == "image_size"
                                    else "") + f", got {value!r}")
        if self.train_subjects + self.test_subjects < 1:
            raise ValueError("train_subjects, test_subjects: expected at least one subject, "
                             "got 0 and 0")
        check_choice(self.background, ("plain", "clutter"), "background")
        for name in ("ambient", "occluders", "keypoint_dropout"):
            value = check_nonnegative(getattr(self, name), name, "a number in [0, 1]")
            if value > 1:
                raise ValueError(f"{name}: expected a number in [0, 1], got {value!r}")
        change = check_nonnegative(self.lighting_change, "lighting_change", "a number in [0, 1)")
        if change >= 1:  # a gain 1 - change would reach 0 (a black frame) or below
            raise ValueError(f"lighting_change: expected a number in [0, 1), got {change!r}")
        for name in ("keypoint_noise", "turn", "beta_std"):
            check_nonnegative(getattr(self, name), name)

    @property
    def num_images(self) -> int:
        """The number of images generated."""
        subjects = self.train_subjects + self.test_subjects
        return subjects * self.clips_per_subject * self.frames_per_clip * self.views


@dataclass
class SyntheticBenchmark:
    """The generated data; ``N`` images, ``S`` subjects, 24 SMPL joints.

    Attributes:
        config: the configuration it was generated from.
        images: ``(N, 3, H, W)`` float images in ``[0, 1]``.
        masks: ``(N, H, W)`` person masks (visible person pixels).
        keypoints: ``(N, 24, 2)`` noisy 2D joints, normalised image coordinates.
        confidence: ``(N, 24)`` 1 for a given keypoint, 0 for a missing one.
        pose: ``(N, 24, 3)`` ground-truth axis-angle pose, root in the camera frame.
        betas: ``(N, 10)`` ground-truth shapes (one per subject).
        joints3d: ``(N, 24, 3)`` ground-truth joints in the camera frame (metres).
        camera: ``(N, 3)`` ground-truth weak-perspective cameras ``(s, tx, ty)``.
        extrinsics: ``(N, 4, 4)`` camera-from-world rotation of each view (the world
            frame is view 0's).
        subject: ``(N,)`` int64 subject of each image (``clip``, ``frame`` and ``view``
            are its other ``(N,)`` int64 indices).
        test: ``(N,)`` bool, images of held-out subjects.
        textures: ``(S, 3, R, R)`` the subjects' texture maps.
    """

    config: SyntheticConfig
    images: torch.Tensor
    masks: torch.Tensor
    keypoints: torch.Tensor
    confidence: torch.Tensor
    pose: torch.Tensor
    betas: torch.Tensor
    joints3d: torch.Tensor
    camera: torch.Tensor
    extrinsics: torch.Tensor
    subject: torch.Tensor
    clip: torch.Tensor
    frame: torch.Tensor
    view: torch.Tensor
    test: torch.Tensor
    textures: torch.Tensor

    def __len__(self) -> int:
        return self.images.shape[0]

    def groups(self, grouping: str = "clip") -> torch.Tensor:
        """Group ids ``(N,)``: one per clip and view (``"clip"``) or per instant (``"instant"``).

        Convention:
            ``"clip"`` groups the frames of one clip seen by one camera (monocular
            video); ``"instant"`` groups the views of one frame (multi-view).

        Args:
            grouping: ``"clip"`` or ``"instant"``.

        Returns:
            ``(N,)`` int64 group ids.

        Raises:
            ValueError: naming ``grouping``, on another value.
        """
        check_choice(grouping, ("clip", "instant"), "grouping")
        c = self.config
        clip_id = self.subject * c.clips_per_subject + self.clip
        if grouping == "clip":
            return clip_id * c.views + self.view
        return clip_id * c.frames_per_clip + self.frame

    def indices(self, split: str) -> torch.Tensor:
        """Indices of the ``"train"`` or ``"test"`` split (or ``"all"``).

        Args:
            split: ``"train"``, ``"test"`` or ``"all"``.

        Returns:
            The int64 indices of the split's images, in order.

        Raises:
            ValueError: naming ``split``, on another value.
        """
        check_choice(split, ("train", "test", "all"), "split")
        if split == "all":
            return torch.arange(len(self))
        keep = self.test if split == "test" else ~self.test
        return torch.nonzero(keep).flatten()

    def samples(
        self, indices: torch.Tensor | None = None, *, grouping: str = "clip",
        labels: str = "keypoints",
    ) -> list[PoseSample]:
        """The samples of the images ``indices`` (all when ``None``).

        Each is a :class:`~kornia_tpose.training.data.dataset.PoseSample`.

        Args:
            indices: which images.
            grouping: ``"clip"`` or ``"instant"``, see :meth:`groups`.
            labels: ``"keypoints"`` (2D keypoints and mask, plus the views'
                ``extrinsics`` when the data is multi-view: calibration, not a 3D label),
                ``"3d"`` (plus pose, betas, joints and extrinsics) or ``"none"`` (images
                only).

        Returns:
            One :class:`~kornia_tpose.training.data.dataset.PoseSample` per index, in
            order.

        Raises:
            ValueError: naming ``labels`` or ``grouping``, on a value not listed above.
        """
        check_choice(labels, ("keypoints", "3d", "none"), "labels")
        indices = torch.arange(len(self)) if indices is None else indices
        group = self.groups(grouping)
        order = self.frame if grouping == "clip" else self.view
        out = []
        for i in indices.tolist():
            kw = {}
            if labels != "none":
                kw.update(keypoints=self.keypoints[i], keypoint_confidence=self.confidence[i],
                          mask=self.masks[i])
                if self.config.views > 1:
                    kw.update(extrinsics=self.extrinsics[i])
            if labels == "3d":
                kw.update(pose=axis_angle_to_rotmat(self.pose[i]), betas=self.betas[i],
                          joints3d=self.joints3d[i], extrinsics=self.extrinsics[i])
            out.append(PoseSample(self.images[i], group=int(group[i]), frame=int(order[i]),
                                  **kw))
        return out


def default_cache_dir() -> Path:
    """``$KORNIA_TPOSE_CACHE/synthetic`` or ``~/.cache/kornia_tpose/synthetic``."""
    root = os.environ.get("KORNIA_TPOSE_CACHE")
    base = Path(root) if root else Path.home() / ".cache" / "kornia_tpose"
    return base / "synthetic"


def _flush(x: torch.Tensor) -> torch.Tensor:
    return torch.where(x.abs() < 1e-9, torch.zeros_like(x), x)


def _background(g: torch.Generator, kind: str, size: int) -> torch.Tensor:
    base = 0.2 + 0.6 * torch.rand(3, 1, 1, generator=g)
    image = base.expand(3, size, size).clone()
    if kind == "clutter":
        ramp = torch.linspace(-0.15, 0.15, size)
        image = image + ramp[None, :, None] * torch.rand(3, 1, 1, generator=g)
        for _ in range(6):
            x0, y0 = (torch.rand(2, generator=g) * size * 0.8).long().tolist()
            w, h = (4 + torch.rand(2, generator=g) * size * 0.3).long().tolist()
            image[:, y0:y0 + h, x0:x0 + w] = torch.rand(3, 1, 1, generator=g)
    return image.clamp(0, 1)


#: The version of what the generator makes from a configuration, part of the cache key:
#: bumped whenever the same configuration gives other data, so that no cache made
#: before is served. 2: clips keep turning across the back view (the root's yaw was
#: clamped to [-pi, pi] before, freezing about one clip in seven).
GENERATOR_VERSION = 2


def _cache_key(config: SyntheticConfig, body: nn.Module, layout: UVLayout) -> str:
    payload = json.dumps(asdict(config), sort_keys=True)
    digest = hashlib.sha1(payload.encode())
    digest.update(f"generator {GENERATOR_VERSION}".encode())
    digest.update(layout.digest().encode())
    digest.update(str(body.num_vertices).encode())
    with torch.no_grad():
        rest = body(pose=torch.zeros(1, body.num_joints, 3)).vertices
    digest.update(f"{float(rest.double().sum()):.6f}".encode())
    return digest.hexdigest()[:16]


def _read_cache(path: Path, config: SyntheticConfig) -> dict | None:
    """The benchmark cached in ``path``; ``None`` (with a warning) when unreadable."""
    try:
        data = torch.load(path, weights_only=True)
    except FileNotFoundError:
        return None
    except Exception as error:  # the zip reader's RuntimeError, the unpickler's, EOFError...
        reason = f"{type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}"
    else:
        names = {f.name for f in fields(SyntheticBenchmark)} - {"config"}
        if (isinstance(data, dict) and set(data) == names
                and all(isinstance(v, torch.Tensor) for v in data.values())
                and data["images"].shape[0] == config.num_images):
            return data
        reason = "it holds something else than the benchmark of this configuration"
    warnings.warn(f"synthetic benchmark cache: cannot use {path} ({reason}); generating the "
                  "benchmark again and replacing the file", UserWarning, stacklevel=3)
    return None


def _write_cache(path: Path, data: dict) -> None:
    """Write ``data`` to ``path`` whole or not at all (a unique temporary file, renamed)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(path) as out:
            torch.save(data, out)
    except OSError as error:  # a full disk or a read-only cache: the data is still good
        warnings.warn(f"synthetic benchmark cache: cannot write {path} ({error}); going on "
                      "without caching it", UserWarning, stacklevel=3)


def make_synthetic_benchmark(
    config: SyntheticConfig,
    body: nn.Module,
    layout: UVLayout,
    *,
    cache_dir: str | Path | None = None,
    use_cache: bool = True,
) -> SyntheticBenchmark:
    """Generate (or load from the cache) the synthetic benchmark of ``config``.

    Args:
        config: what to generate.
        body: an SMPL-layout body model (24 joints, ``lbs_weights``, ``faces``).
        layout: the body's UV layout (:func:`~kornia_tpose.texture.load_uv_obj`).
        cache_dir: where cached benchmarks live; :func:`default_cache_dir` when ``None``.
        use_cache: read and write the cache.

    Returns:
        The :class:`SyntheticBenchmark`.

    Raises:
        TypeError: naming ``config``, when it is not a :class:`SyntheticConfig`.
        ValueError: naming ``body``, when it has another number of joints than 24.

    Warns:
        UserWarning: when the cache file cannot be read (it is generated again and
            replaced) or written (the benchmark is returned all the same).

    Example:
        >>> from kornia_tpose.body.synthetic import synthetic_smpl, write_synthetic_model
        >>> from kornia_tpose.texture import load_uv_obj
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as d:
        ...     layout = load_uv_obj(write_synthetic_model(d).obj)
        ...     cfg = SyntheticConfig(train_subjects=1, test_subjects=0, clips_per_subject=1,
        ...                           frames_per_clip=2, image_size=32, texture_resolution=32)
        ...     data = make_synthetic_benchmark(cfg, synthetic_smpl(), layout, use_cache=False)
        >>> data.images.shape, data.keypoints.shape
        (torch.Size([2, 3, 32, 32]), torch.Size([2, 24, 2]))
    """
    if not isinstance(config, SyntheticConfig):
        raise TypeError(f"config: expected a SyntheticConfig, got {type(config).__name__}")
    if body.num_joints != 24:
        raise ValueError(f"body: expected an SMPL-layout body (24 joints), got {body.num_joints}")
    path = None
    if use_cache:
        folder = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        path = folder / f"{_cache_key(config, body, layout)}.pt"
        cached = _read_cache(path, config) if path.exists() else None
        if cached is not None:
            return SyntheticBenchmark(config=config, **cached)
    data = _generate(config, body, layout)
    if path is not None:
        _write_cache(path, data)
    return SyntheticBenchmark(config=config, **data)


@torch.no_grad()
def _generate(config: SyntheticConfig, body: nn.Module, layout: UVLayout) -> dict:
    c = config
    g = torch.Generator().manual_seed(c.seed)
    size, supersample = c.image_size, 2
    faces = body.faces
    uv = torch.as_tensor(layout.uv, dtype=torch.float32)
    uv_faces = torch.as_tensor(layout.uv_faces, dtype=torch.int64)
    atlas = UVAtlas.from_layout(layout, c.texture_resolution)
    rest = body(pose=torch.zeros(1, 24, 3)).vertices[0]
    out: dict[str, list] = {k: [] for k in (
        "images", "masks", "keypoints", "confidence", "pose", "betas", "joints3d", "camera",
        "extrinsics", "subject", "clip", "frame", "view", "test")}
    textures = []
    num_subjects = c.train_subjects + c.test_subjects
    for subject in range(num_subjects):
        texture = clothing_texture(atlas, rest, faces, body.lbs_weights, g)
        textures.append(texture)
        betas = c.beta_std * torch.randn(1, body.num_betas, generator=g)
        for clip_index in range(c.clips_per_subject):
            clip = generate_clip(c.frames_per_clip, g, turn=c.turn)
            background = _background(g, c.background, size * supersample)
            # towards the light, about the camera's direction; render_mesh normalises it
            light = torch.tensor([0.0, 0.0, -1.0]) + 0.6 * torch.randn(3, generator=g)
            jitter = 0.1 * (torch.rand(2, generator=g) - 0.5)
            for view in range(c.views):
                yaw = 2 * math.pi * view / c.views
                view_rot = axis_angle_to_rotmat(torch.tensor([0.0, yaw, 0.0]))
                pose = clip.pose.clone()
                root = view_rot @ axis_angle_to_rotmat(pose[:, 0])
                pose[:, 0] = rotmat_to_axis_angle(root)
                t = pose.shape[0]
                result = body(pose=pose, betas=betas.expand(t, -1))
                verts, joints = result.vertices, result.joints
                height = float(rest[:, 1].max() - rest[:, 1].min())
                scale = torch.full((t,), 1.6 / height)
                centre = joints[:, 0, :2]
                trans = -scale[:, None] * centre + jitter
                cam = WeakPerspectiveCamera(scale, trans)
                gain = 1 + c.lighting_change * (2 * torch.rand(t, generator=g) - 1)
                rendered = render_mesh(
                    verts, faces, cam, (size * supersample,) * 2, texture=texture[None], uv=uv,
                    uv_faces=uv_faces, lighting=Lighting(c.ambient, 1 - c.ambient,
                                                         light.expand(t, 3), flat=True),
                )
                image, mask = rendered.image, rendered.mask[:, 0]
                image = image * gain[:, None, None, None]
                image = image + (1 - mask[:, None]) * background
                if c.occluders > 0:
                    image, mask = _occlude(image, mask, g, c.occluders)
                image = F.avg_pool2d(image, supersample).clamp(0, 1)
                mask = (F.avg_pool2d(mask[:, None], supersample)[:, 0] > 0.5).float()
                kp = cam.project(joints)
                kp = kp + c.keypoint_noise * (2.0 / size) * torch.randn(kp.shape, generator=g)
                conf = (torch.rand(t, 24, generator=g) >= c.keypoint_dropout).float()
                conf = conf * (kp.abs() < 1).all(-1).float()
                extr = torch.eye(4).repeat(t, 1, 1)
                extr[:, :3, :3] = view_rot
                out["images"].append(_flush(image))
                out["masks"].append(mask)
                out["keypoints"].append(_flush(kp))
                out["confidence"].append(conf)
                out["pose"].append(_flush(pose))
                out["betas"].append(_flush(betas.expand(t, -1)))
                out["joints3d"].append(_flush(joints))
                out["camera"].append(_flush(torch.cat([scale[:, None], trans], -1)))
                out["extrinsics"].append(_flush(extr))
                for name, value in (("subject", subject), ("clip", clip_index), ("view", view)):
                    out[name].append(torch.full((t,), value, dtype=torch.int64))
                out["frame"].append(torch.arange(t))
                out["test"].append(torch.full((t,), subject >= c.train_subjects))
    data = {k: torch.cat(v) for k, v in out.items()}
    data["textures"] = torch.stack(textures)
    return data


def _occlude(
    image: torch.Tensor, mask: torch.Tensor, g: torch.Generator, probability: float
) -> tuple[torch.Tensor, torch.Tensor]:
    size = image.shape[-1]
    image, mask = image.clone(), mask.clone()
    for b in range(image.shape[0]):
        if float(torch.rand((), generator=g)) >= probability:
            continue
        ys, xs = torch.nonzero(mask[b] > 0, as_tuple=True)
        if ys.numel() == 0:
            continue
        cy = int(ys[int(torch.randint(ys.numel(), (1,), generator=g))])
        cx = int(xs[int(torch.randint(xs.numel(), (1,), generator=g))])
        half = int(size * (0.08 + 0.08 * float(torch.rand((), generator=g))))
        y0, y1 = max(cy - half, 0), min(cy + half, size)
        x0, x1 = max(cx - half, 0), min(cx + half, size)
        image[b, :, y0:y1, x0:x1] = torch.rand(3, 1, 1, generator=g)
        mask[b, y0:y1, x0:x1] = 0
    return image, mask
