"""The SPIN crop convention, the data's colour order and the synthetic people's framing.

SPIN's box: centre ``center`` (pixels), side ``200 * scale``; its crop is the box
resized to the crop size, and SPIN normalises a keypoint as ``2 * p' / S - 1`` where
``p'`` is the keypoint in the crop (``utils/imutils.py``: ``get_transform`` maps the
centre to ``S / 2``; ``j2d_processing``). Both give a keypoint ``p`` of the image the
normalised position ``(p - center) / (100 * scale)``, whatever the crop size: checked
here to a few 1e-6, where the existing test allows a pixel. OpenCV reads and writes
images in BGR order; the tensors are RGB. The synthetic benchmark's clips turn the
person all the way round ("the yaw also starts at a random angle, so clips show the
person from all sides") and its cameras frame the person (pelvis at the centre, up
to a jitter of 0.05) whatever the body's size and position.
"""

import math
from types import SimpleNamespace

import cv2
import numpy as np
import torch
from scipy.spatial.transform import Rotation
from torch import nn

from kornia_tpose.training.data.folder import load_folder, write_folder
from kornia_tpose.training.data.spin_data import SPIN_J24_TO_SMPL, SpinNpzDataset
from kornia_tpose.training.synthetic.benchmark import SyntheticConfig, make_synthetic_benchmark
from kornia_tpose.training.synthetic.motion import generate_clip


def _write_spin(tmp_path, image_bgr, center, scale, part):
    (tmp_path / "seq").mkdir()
    cv2.imwrite(str(tmp_path / "seq" / "0000.png"), image_bgr)
    np.savez(tmp_path / "train.npz", imgname=np.array(["seq/0000.png"]),
             center=np.array([center], dtype=np.float64), scale=np.array([scale]),
             part=np.array([part], dtype=np.float64))
    return tmp_path / "train.npz"


def test_spin_keypoints_are_normalised_by_the_box_centre_and_half_side(tmp_path):
    center, scale = (83.0, 57.5), 0.37  # box side 74 pixels
    half = 100.0 * scale
    rng = np.random.default_rng(3)
    part = np.zeros((24, 3))
    part[:, :2] = np.array(center) + rng.uniform(-half, half, size=(24, 2))
    part[:, 2] = 1.0
    part[0, :2] = center  # right ankle: the box centre, the crop's centre (0, 0)
    part[1, :2] = (center[0] - half, center[1] - half)  # right knee: the box's top-left
    part[2, :2] = (center[0] + half, center[1] + half)  # right hip: its bottom-right
    path = _write_spin(tmp_path, np.zeros((120, 160, 3), np.uint8), center, scale, part)
    for size in (32, 57):
        sample = SpinNpzDataset(path, tmp_path, image_size=size)[0]
        for spin, smpl in enumerate(SPIN_J24_TO_SMPL):
            if smpl < 0:
                continue
            expected = (part[spin, :2] - np.array(center)) / half
            got = sample.keypoints[smpl].double().numpy()
            np.testing.assert_allclose(got, expected, rtol=0, atol=5e-6, err_msg=str(spin))
        np.testing.assert_allclose(sample.keypoints[SPIN_J24_TO_SMPL[0]].numpy(), [0, 0],
                                   atol=5e-6)
        np.testing.assert_allclose(sample.keypoints[SPIN_J24_TO_SMPL[1]].numpy(), [-1, -1],
                                   atol=5e-6)
        np.testing.assert_allclose(sample.keypoints[SPIN_J24_TO_SMPL[2]].numpy(), [1, 1],
                                   atol=5e-6)


def test_spin_crop_is_rgb_and_samples_the_box(tmp_path):
    # red grows to the right and green downwards: bilinear sampling of such affine
    # ramps is exact, so every crop pixel is known from where its centre falls
    height, width = 64, 60
    y, x = np.mgrid[0:height, 0:width].astype(np.float64)
    red, green, blue = 4.0 * x, 3.0 * y, np.full_like(x, 200.0)
    rgb = np.stack([red, green, blue], -1)
    center, scale, size = (30.0, 32.0), 0.2, 40  # box side 40: one crop pixel per pixel
    part = np.zeros((24, 3))
    path = _write_spin(tmp_path, rgb[..., ::-1].astype(np.uint8), center, scale, part)
    image = SpinNpzDataset(path, tmp_path, image_size=size)[0].image.double().numpy() * 255
    # crop pixel (i, j) has its centre at p = center + (j - (size - 1) / 2) * side / size
    j = np.arange(size, dtype=np.float64)
    source_x = center[0] + (j - (size - 1) / 2) * (200.0 * scale) / size
    source_y = center[1] + (j - (size - 1) / 2) * (200.0 * scale) / size
    np.testing.assert_allclose(image[2], 200.0, atol=0.5)
    np.testing.assert_allclose(image[0], np.broadcast_to(4.0 * source_x, (size, size)),
                               rtol=0, atol=0.75)
    np.testing.assert_allclose(image[1], np.broadcast_to(3.0 * source_y[:, None], (size, size)),
                               rtol=0, atol=0.75)


def test_write_folder_writes_png_files_opencv_reads_as_the_same_colours(tmp_path):
    g = torch.Generator().manual_seed(0)
    images = torch.rand(2, 3, 6, 6, generator=g)
    images[0, 0], images[0, 1], images[0, 2] = 1.0, 0.0, 0.5  # image 0: one colour
    keypoints = torch.rand(2, 4, 2, generator=g) * 2 - 1
    root = write_folder(tmp_path, images, keypoints, torch.ones(2, 4), torch.tensor([0, 0]),
                        torch.tensor([0, 1]))
    data = load_folder(root, image_size=6, num_joints=4)
    expected = (images.permute(0, 2, 3, 1).numpy() * 255).round()
    for i, name in enumerate(data.names):
        bgr = cv2.imread(str(root / name), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(bgr[..., ::-1], expected[i])
    torch.testing.assert_close(data.images, torch.from_numpy(expected).permute(0, 3, 1, 2)
                               .float() / 255, rtol=0, atol=1e-6)


def test_clips_show_the_person_from_all_sides():
    g = torch.Generator().manual_seed(0)
    yaws = []
    for _ in range(40):
        clip = generate_clip(4, g, turn=0.35)
        # body_pose[:, 0] is the turn R_y(yaw) alone: read the yaw with scipy
        matrices = Rotation.from_rotvec(clip.body_pose[:, 0].double().numpy()).as_matrix()
        np.testing.assert_allclose(matrices[:, 1], [[0.0, 1.0, 0.0]] * 4, atol=1e-5)
        yaw = np.arctan2(matrices[:, 0, 2], matrices[:, 0, 0])
        step = np.angle(np.exp(1j * np.diff(yaw)))
        assert np.abs(step).max() <= 0.35 + 1e-5
        yaws.extend(yaw.tolist())
    yaws = np.abs(np.array(yaws))
    assert (yaws < 0.5).any() and (yaws > 2.5).any()  # facing the camera, and from behind
    assert ((yaws > 1.2) & (yaws < 1.9)).any()  # and side on


class _Moved(nn.Module):
    """A body made ``factor`` times larger and moved by ``offset`` (metres)."""

    def __init__(self, body, factor, offset):
        super().__init__()
        self.body, self.factor = body, factor
        self.offset = torch.tensor(offset)
        for name in ("num_joints", "num_betas", "num_vertices", "faces", "lbs_weights"):
            setattr(self, name, getattr(body, name))

    def forward(self, pose, betas=None):
        out = self.body(pose=pose, betas=betas)
        return SimpleNamespace(vertices=out.vertices * self.factor + self.offset,
                               joints=out.joints * self.factor + self.offset)


def test_synthetic_cameras_centre_the_pelvis_whatever_the_body_size_and_position(
        synthetic_body_and_layout):
    body, layout = synthetic_body_and_layout
    config = SyntheticConfig(train_subjects=1, test_subjects=0, clips_per_subject=2,
                             frames_per_clip=2, image_size=16, texture_resolution=16,
                             keypoint_noise=0.0, seed=3)
    for factor, offset in ((2.0, (0.8, -0.6, 0.0)), (0.5, (-0.3, 0.4, 0.1))):
        data = make_synthetic_benchmark(config, _Moved(body, factor, offset), layout,
                                        use_cache=False)
        camera = data.camera.double().numpy()
        pelvis = data.joints3d[:, 0].double().numpy()
        # the paper's weak perspective x = s * X_xy + t (no rotation: the camera frame)
        projected = camera[:, :1] * pelvis[:, :2] + camera[:, 1:]
        assert np.abs(projected).max() <= 0.05 + 1e-6, (factor, projected)
        # and the scale makes the rest height 1.6 (80% of the image), as for any body
        rest = body(pose=torch.zeros(1, 24, 3)).vertices[0, :, 1]
        height = factor * float(rest.max() - rest.min())
        assert math.isclose(float(camera[0, 0]), 1.6 / height, rel_tol=1e-5)
