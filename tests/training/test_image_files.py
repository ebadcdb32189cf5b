"""Image headers read before decoding (issue 14): a file declaring a huge image is refused
by name, without OpenCV allocating it. The oracle for the header reader is OpenCV's own
decoding of files OpenCV wrote."""

import json
import struct
import zlib

import cv2
import numpy as np
import pytest

from kornia_tpose.training.data import image_files
from kornia_tpose.training.data.folder import load_folder
from kornia_tpose.training.data.image_files import (
    ImageHeader,
    decode_image,
    read_image,
    read_image_header,
)
from kornia_tpose.training.data.spin_data import SpinNpzDataset

RNG = np.random.default_rng(0)
COLOUR = RNG.integers(0, 255, (37, 53, 3), dtype=np.uint8)
GREY = COLOUR[..., 0].copy()
ALPHA = np.dstack([COLOUR, GREY])

# (suffix, image, encoder parameters, expected channels and bits)
WRITTEN = [
    (".png", COLOUR, [], 3, 8), (".png", GREY, [], 1, 8), (".png", ALPHA, [], 4, 8),
    (".png", COLOUR.astype(np.uint16) * 257, [], 3, 16),
    (".jpg", COLOUR, [], 3, 8), (".jpg", GREY, [], 1, 8),
    (".jpg", COLOUR, [cv2.IMWRITE_JPEG_PROGRESSIVE, 1], 3, 8),
    (".bmp", COLOUR, [], 3, 8), (".bmp", GREY, [], 3, 8), (".bmp", ALPHA, [], 4, 8),
    (".webp", COLOUR, [cv2.IMWRITE_WEBP_QUALITY, 80], 4, 8),  # VP8 (lossy)
    (".webp", COLOUR, [cv2.IMWRITE_WEBP_QUALITY, 101], 4, 8),  # VP8L (lossless)
    (".webp", ALPHA, [cv2.IMWRITE_WEBP_QUALITY, 80], 4, 8),  # VP8X (lossy with alpha)
    (".tif", COLOUR, [], 3, 8), (".tif", GREY, [], 1, 8),
    (".tif", COLOUR.astype(np.uint16) * 257, [], 3, 16),
    (".ppm", COLOUR, [], 3, 8), (".pgm", GREY, [], 1, 8),
    (".pgm", GREY.astype(np.uint16) * 257, [], 1, 16), (".pbm", GREY, [], 1, 8),
    (".pfm", COLOUR.astype(np.float32), [], 3, 32),  # read, then refused (float)
]


def _encode(suffix, image, params=()):
    ok, buffer = cv2.imencode(suffix, image, list(params))
    assert ok
    return buffer.tobytes()


@pytest.mark.parametrize("suffix, image, params, channels, bits", WRITTEN)
def test_headers_give_the_size_opencv_decodes(suffix, image, params, channels, bits):
    raw = _encode(suffix, image, params)
    header = read_image_header(raw)
    decoded = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR)
    assert (header.height, header.width) == decoded.shape[:2] == (37, 53)
    assert (header.channels, header.bits) == (channels, bits)
    if bits > 16:  # floating point: see test_float_images_are_refused_by_their_header
        return
    assert np.array_equal(decode_image(raw, "x"), decoded)


def _tiff(width, height):
    """A little-endian TIFF header: one IFD with width, height (LONG) and 3 samples."""
    entries = [(256, 4, 1, width), (257, 4, 1, height), (277, 3, 1, 3)]
    ifd = struct.pack("<H", len(entries)) + b"".join(
        struct.pack("<HHII", *e) for e in entries) + b"\0\0\0\0"
    return b"II*\0" + struct.pack("<I", 8) + ifd + bytes(64)


def _patched(suffix, image, offset_of, fmt, width, height, params=()):
    raw = bytearray(_encode(suffix, image, params))
    at = offset_of(bytes(raw))
    values = (height, width) if fmt.startswith("h") else (width, height)
    struct.pack_into(fmt.lstrip("h"), raw, at, *values)
    return bytes(raw)


def _replace(raw, at, data):
    return raw[:at] + data + raw[at + len(data):]


def _sof(raw):
    return raw.index(b"\xff\xc0") + 5  # height, width after length and precision


# Files that declare a huge image and hold almost nothing (each a few hundred bytes).
CRAFTED = {
    "png": lambda: _patched(".png", COLOUR, lambda r: 16, ">II", 100000, 100000),
    "jpeg": lambda: _patched(".jpg", COLOUR, _sof, "h>HH", 60000, 60000),
    "bmp": lambda: _patched(".bmp", COLOUR, lambda r: 18, "<ii", 100000, -100000),
    "webp-vp8l": lambda: _replace(_encode(".webp", COLOUR, [cv2.IMWRITE_WEBP_QUALITY, 101]),
                                  21, struct.pack("<I", 16383 | 16383 << 14)),
    "webp-vp8x": lambda: _replace(_encode(".webp", ALPHA, [cv2.IMWRITE_WEBP_QUALITY, 80]),
                                  24, (99999).to_bytes(3, "little") * 2),
    "tiff": lambda: _tiff(100000, 100000),
    "netpbm": lambda: b"P6\n# a comment\n100000 100000\n255\n" + bytes(64),
}


@pytest.mark.parametrize("kind", CRAFTED)
def test_a_header_declaring_a_huge_image_is_refused_before_decoding(monkeypatch, kind):
    raw = CRAFTED[kind]()
    header = read_image_header(raw)
    assert header.decoded_bytes > image_files.MAX_IMAGE_BYTES
    calls = []
    monkeypatch.setattr(cv2, "imdecode", lambda *a: calls.append(a))
    with pytest.raises(ValueError, match=rf"^images/x: the {header.format.upper()} header "
                       rf"declares {header.width} x {header.height} pixels, .* bytes decoded, "
                       r"more than the 268435456 allowed .*MAX_IMAGE_BYTES\); not decoded$"):
        decode_image(raw, "images/x")
    assert calls == []  # OpenCV never saw it


def _png_bomb(width, height):
    """A valid grey PNG of zeros: about 0.1% of its decoded size on disk."""
    def chunk(kind, data):
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data)))
    packer = zlib.compressobj(9)
    row = bytes(width + 1)  # filter byte + samples
    body = b"".join(packer.compress(row) for _ in range(height)) + packer.flush()
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0,
                                                               0, 0, 0))
            + chunk(b"IDAT", body) + chunk(b"IEND", b""))


def test_a_real_decompression_bomb_is_refused(tmp_path, monkeypatch):
    # 10000 x 10000 grey: 100 MB of zeros in ~100 kB; OpenCV's own limit (2**30 pixels)
    # lets it through and would allocate 300 MB for the colour image
    raw = _png_bomb(10000, 10000)
    assert len(raw) < 1_000_000
    small = _png_bomb(40, 30)
    assert cv2.imdecode(np.frombuffer(small, np.uint8), cv2.IMREAD_COLOR).shape == (30, 40, 3)
    assert decode_image(small, "x").shape == (30, 40, 3)  # the same writer, a valid file
    file = tmp_path / "bomb.png"
    file.write_bytes(raw)
    monkeypatch.setattr(cv2, "imdecode", lambda *a: pytest.fail("decoded"))
    with pytest.raises(ValueError, match=rf"^{file}: the PNG header declares 10000 x 10000 "
                       r"pixels, 1 channel\(s\) of 8 bits: 300000000 bytes decoded"):
        read_image(file)


def test_the_limit_is_a_setting(monkeypatch):
    raw = _encode(".png", COLOUR)
    assert read_image_header(raw).decoded_bytes == 53 * 37 * 3
    with pytest.raises(ValueError, match=r"more than the 5000 allowed"):
        decode_image(raw, "x", max_bytes=5000)
    assert decode_image(raw, "x", max_bytes=53 * 37 * 3).shape == (37, 53, 3)
    monkeypatch.setattr(image_files, "MAX_IMAGE_BYTES", 100)
    with pytest.raises(ValueError, match=r"more than the 100 allowed"):
        decode_image(raw, "x")


def _jpeg_with_thumbnail():
    """A JPEG whose EXIF segment (APP1) holds an 8 x 8 thumbnail JPEG before the frame."""
    main = _encode(".jpg", COLOUR)
    thumb = _encode(".jpg", np.zeros((8, 8, 3), np.uint8))
    payload = b"Exif\0\0" + thumb
    return main[:2] + b"\xff\xe1" + struct.pack(">H", len(payload) + 2) + payload + main[2:]


@pytest.mark.parametrize("raw, message", [
    (b"GIF89a" + bytes(20), r"not a PNG, JPEG, BMP, WebP, TIFF or Netpbm image"),
    (_encode(".png", COLOUR)[:20], r"a PNG header cut short \(a truncated file of 20 bytes\)"),
    (_encode(".jpg", COLOUR)[:30], r"a JPEG header cut short"),
    (b"\xff\xd8\xff\xda\x00\x02", r"a JPEG file whose image data comes before its frame"),
    (b"\xff\xd8\x00\x00", r"a JPEG file with no segment marker at byte 2"),
    (b"\xff\xd8\xff\xe0\x00\x00", r"a JPEG segment of length 0"),
    (_patched(".png", COLOUR, lambda r: 16, ">II", 0, 37), r"a PNG header declaring 0 x 37"),
    (_patched(".jpg", COLOUR, _sof, "h>HH", 53, 0), r"a JPEG header declaring 53 x 0"),
    (b"P6\n-5 7\n255\n" + bytes(9), r"a Netpbm header whose sizes are not whole numbers"),
    (b"P5\n" + b"#" * 5000 + b"\n5 7\n255\n" + bytes(40), r"a Netpbm header longer than"),
    (b"II+\0" + bytes(12), r"a BigTIFF file"),
    (b"II*\0\x08\0\0\0\x00\x00" + bytes(8), r"a TIFF file whose first image has no width"),
    (b"RIFF\0\0\0\0WEBPABCD" + bytes(20), r"a WebP file with the unknown chunk b'ABCD'"),
])
def test_unreadable_headers_are_refused(raw, message):
    with pytest.raises(ValueError, match=message):
        read_image_header(raw)
    with pytest.raises(ValueError, match=r"^src: " + message):
        decode_image(raw, "src")


def test_jpeg_thumbnails_before_the_frame_are_skipped():
    raw = _jpeg_with_thumbnail()
    assert cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR).shape == (37, 53, 3)
    assert read_image_header(raw) == ImageHeader("jpeg", 53, 37, 3, 8)


@pytest.mark.parametrize("suffix, image, params, channels, bits", WRITTEN[::3])
def test_truncated_and_flipped_headers_give_a_header_or_a_value_error(
        suffix, image, params, channels, bits):
    raw = _encode(suffix, image, params)
    rng = np.random.default_rng(len(raw))
    variants = [raw[:n] for n in range(0, min(len(raw), 200), 3)]
    for _ in range(200):
        flipped = bytearray(raw[:400])
        for at in rng.integers(0, len(flipped), 3):
            flipped[at] ^= 1 << int(rng.integers(8))
        variants.append(bytes(flipped))
    for variant in variants:
        try:
            header = read_image_header(variant)
        except ValueError:
            continue
        assert header.width > 0 and header.height > 0 and header.decoded_bytes > 0


def _folder(root, count=2):
    (root / "images").mkdir(parents=True)
    entries = []
    for i in range(count):
        cv2.imwrite(str(root / f"images/{i}.png"), np.zeros((20, 40, 3), np.uint8))
        entries.append({"image": f"images/{i}.png", "group": 0, "frame": i,
                        "keypoints": [[1.0, 2.0, 1.0], [3.0, 4.0, 1.0]]})
    (root / "annotations.json").write_text(json.dumps(entries))


@pytest.mark.parametrize("kind", ["png", "jpeg", "tiff"])
def test_the_data_folder_refuses_a_crafted_image_by_name(tmp_path, monkeypatch, kind):
    # the reproducer: a header declaring 100000 x 100000 pixels went to OpenCV
    _folder(tmp_path)
    (tmp_path / "images/1.png").write_bytes(CRAFTED[kind]())
    monkeypatch.setattr(cv2, "imdecode", pytest.fail)
    with pytest.raises(ValueError, match=r"annotations.json: entry 1: field 'image': cannot "
                       r"read the image 'images/1.png': the [A-Z]+ header declares \d+ x \d+ "
                       r"pixels"):
        load_folder(tmp_path, image_size=8)


def _spin(root, names):
    (root / "seq").mkdir(exist_ok=True)
    for name in names:
        if not name.startswith(("/", "..")):
            cv2.imwrite(str(root / name), np.zeros((120, 160, 3), np.uint8))
    n = len(names)
    part = np.concatenate([np.full((n, 24, 2), 60.0), np.ones((n, 24, 1))], -1)  # pixels
    np.savez(root / "train.npz", imgname=np.array(names), center=np.full((n, 2), 60.0),
             scale=np.full(n, 0.5), part=part)
    return root / "train.npz"


def test_spin_crops_refuse_a_crafted_image_by_name(tmp_path, monkeypatch):
    path = _spin(tmp_path, ["seq/0.png", "seq/1.png"])
    data = SpinNpzDataset(path, tmp_path, image_size=16)
    assert data[0].image.shape == (3, 16, 16)
    (tmp_path / "seq/1.png").write_bytes(CRAFTED["png"]())
    monkeypatch.setattr(cv2, "imdecode", pytest.fail)
    # Replaced after the dataset was made: refused when read.
    with pytest.raises(ValueError, match=rf"^{path}: image 1: cannot read {tmp_path}/seq/1.png: "
                       r"the PNG header declares 100000 x 100000 pixels"):
        data[1]
    # A new dataset refuses it when made, from the header alone.
    with pytest.raises(ValueError, match=rf"^{path}: field 'imgname': entry 1: cannot read "
                       rf"{tmp_path}/seq/1.png: the PNG header declares 100000 x 100000"):
        SpinNpzDataset(path, tmp_path, image_size=16)


@pytest.mark.parametrize("name,expected", [
    ("../outside.png", r"a path inside image_root without '\.\.', got '\.\./outside.png'"),
    ("/etc/passwd", r"a path relative to image_root, got the absolute path '/etc/passwd'"),
    ("seq/../../x.png", r"a path inside image_root without '\.\.', got 'seq/\.\./\.\./x.png'"),
])
def test_spin_image_names_stay_inside_the_root(tmp_path, name, expected):
    path = _spin(tmp_path, ["seq/0.png", name])
    with pytest.raises(ValueError, match=rf"field 'imgname': entry 1: expected {expected}$"):
        SpinNpzDataset(path, tmp_path)


def test_check_image_file_reads_past_its_prefix_where_the_header_is(tmp_path):
    # a JPEG whose frame header follows 100 kB of metadata (more than the 64 KiB read first)
    main = _encode(".jpg", COLOUR)
    comment = b"\xff\xfe" + struct.pack(">H", 50002) + bytes(50000)
    file = tmp_path / "late.jpg"
    file.write_bytes(main[:2] + comment + comment + main[2:])
    assert cv2.imread(str(file)).shape == (37, 53, 3)
    assert image_files.check_image_file(file, "src") == ImageHeader("jpeg", 53, 37, 3, 8)
    with pytest.raises(FileNotFoundError, match=r"^src: no such file"):
        image_files.check_image_file(tmp_path / "missing.png", "src")
    (tmp_path / "short.png").write_bytes(_encode(".png", COLOUR)[:20])
    with pytest.raises(ValueError, match=r"^src: a PNG header cut short"):
        image_files.check_image_file(tmp_path / "short.png", "src")


@pytest.mark.parametrize("suffix,kind", [
    (".pfm", "NETPBM header declares 32-bit floating-point samples"),
    (".tif", "TIFF header declares 32-bit floating-point \\(or 32-bit integer\\) samples"),
])
def test_float_images_are_refused_by_their_header(tmp_path, monkeypatch, suffix, kind):
    """A PFM decoded as black (OpenCV casts its floats to 8 bits without scaling: mean
    0.004 where the PNG of the same values gives 0.78); a float TIFF was refused as "not
    an image OpenCV decodes (truncated?)". Both files are written by OpenCV."""
    _folder(tmp_path)
    values = (COLOUR[:20, :40].astype(np.float32) / 255)
    assert cv2.imwrite(str(tmp_path / f"images/1{suffix}"), values)
    entries = json.loads((tmp_path / "annotations.json").read_text())
    entries[1]["image"] = f"images/1{suffix}"
    (tmp_path / "annotations.json").write_text(json.dumps(entries))
    monkeypatch.setattr(cv2, "imdecode", pytest.fail)  # refused before decoding
    message = (rf"annotations.json: entry 1: field 'image': cannot read the image "
               rf"'images/1{suffix}': the {kind}; expected an image of 8 or 16 bits")
    with pytest.raises(ValueError, match=message):
        load_folder(tmp_path, image_size=8)
    raw = (tmp_path / f"images/1{suffix}").read_bytes()
    with pytest.raises(ValueError, match=rf"^x: the {kind}"):
        decode_image(raw, "x")


def _exif_jpeg(path, orientation=6):
    """Stored 32 wide, 16 tall: red left half, green right half, with an EXIF orientation."""
    from PIL import Image

    stored = np.zeros((16, 32, 3), np.uint8)
    stored[:, :16, 0] = 255
    stored[:, 16:, 1] = 255
    image = Image.fromarray(stored)
    exif = image.getexif()
    exif[0x0112] = orientation
    image.save(path, format="JPEG", exif=exif, quality=100)


def _displayed(path):
    """The image as a viewer shows it (PIL applies the EXIF orientation): the reference."""
    from PIL import Image, ImageOps

    return np.asarray(ImageOps.exif_transpose(Image.open(path)).convert("RGB"))


def test_pixel_coordinates_refer_to_the_exif_oriented_image(tmp_path):
    """Keypoints are in the frame cv2.imread shows (EXIF orientation applied), as SPIN
    reads its images: the stored 32 x 16 JPEG with orientation 6 is a 16 x 32 image."""
    _folder(tmp_path)
    _exif_jpeg(tmp_path / "images/1.jpg")
    shown = _displayed(tmp_path / "images/1.jpg")
    assert shown.shape == (32, 16, 3) and shown[:12, :, 0].mean() > 240  # red on top
    entries = json.loads((tmp_path / "annotations.json").read_text())
    entries[1]["image"] = "images/1.jpg"
    entries[1]["keypoints"] = [[4.0, 8.0, 1.0], [12.0, 30.0, 1.0]]
    (tmp_path / "annotations.json").write_text(json.dumps(entries))
    data = load_folder(tmp_path, image_size=32)
    padded = np.zeros((32, 32, 3), np.uint8)
    padded[:, 8:24] = shown  # padded to a square, centred: 8 columns each side
    got = (data.images[1].permute(1, 2, 0).numpy() * 255).round()
    assert np.abs(got - padded).max() <= 8  # two JPEG decoders
    # pixel centre (u, v) of the 32 x 32 square -> (2 u + 1) / 32 - 1
    expected = [[(2 * (4 + 8) + 1) / 32 - 1, (2 * 8 + 1) / 32 - 1],
                [(2 * (12 + 8) + 1) / 32 - 1, (2 * 30 + 1) / 32 - 1]]
    assert np.allclose(data.keypoints[1].numpy(), expected, atol=1e-6)


def test_spin_boxes_are_checked_against_the_oriented_image(tmp_path):
    """A box inside the oriented 16 x 32 image but below the stored 32 x 16 one is kept,
    and its crop is that part of the oriented image."""
    (tmp_path / "seq").mkdir()
    _exif_jpeg(tmp_path / "seq/0.jpg")
    shown = _displayed(tmp_path / "seq/0.jpg")
    np.savez(tmp_path / "train.npz", imgname=np.array(["seq/0.jpg"]),
             center=np.array([[3.5, 27.5]]), scale=np.array([8 / 200]),
             part=np.tile([3.5, 27.5, 1.0], (1, 24, 1)))  # keypoints in the box
    data = SpinNpzDataset(tmp_path / "train.npz", tmp_path, image_size=8)
    crop = (data[0].image.permute(1, 2, 0).numpy() * 255).round()
    # side 8 around the pixel centre (3.5, 27.5): columns 0..7, rows 24..31 (all below
    # the stored image's 16 rows), green
    assert np.abs(crop - shown[24:32, 0:8]).max() <= 8
    assert crop[..., 1].mean() > 240
