"""Image files from outside: the size a header declares is checked before decoding.

A file of a few hundred bytes can declare an image of 100000 x 100000 pixels, and a
few megabytes of compressed zeros can decode to gigabytes (a decompression bomb):
OpenCV allocates the whole image before it reads a pixel, and its own limit (2**30
pixels, 3 GiB in colour) is far above what a data set needs. So the readers of the
data folder (:func:`~kornia_tpose.training.data.folder.load_folder`) and of SPIN's
``.npz`` files (:class:`~kornia_tpose.training.data.spin_data.SpinNpzDataset`) read the width,
height, channels and bits per sample from the file's header first
(:func:`read_image_header`) and refuse, naming the file, an image whose decoded size
``width * height * max(channels, 3) * bytes per sample`` exceeds
:data:`MAX_IMAGE_BYTES`, before anything is decoded.

Headers read: PNG, JPEG (baseline, progressive, lossless; the frame header ``SOFn``,
skipping the segments before it, EXIF thumbnails included), BMP, WebP (lossy,
lossless, extended), TIFF (the first image, which is the one OpenCV decodes) and
the Netpbm family (PBM, PGM, PPM, PFM). A file in another format, or whose header is
cut short or declares a zero size, is refused: its size cannot be checked.

Images of 8 or 16 bits per sample are accepted (16-bit ones are scaled to 8 bits by
OpenCV). Floating-point images, PFM and 32-bit TIFF, are refused from their header:
their values have no fixed range, and OpenCV's colour decoding casts them to 8 bits
without scaling (a PFM of values in ``[0, 1]`` decodes as black).

Pixel coordinates (keypoints, boxes) refer to the image as OpenCV's ``cv2.imread``
shows it with its default flags, as SPIN reads its images: with the file's EXIF
orientation applied (a JPEG stored 32 wide and 16 tall with orientation 6 is a 16 x 32
image), which :func:`decode_image` does too; the header's width and height are those
stored in the file, before that rotation.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

__all__ = [
    "MAX_IMAGE_BYTES",
    "ImageHeader",
    "check_image_file",
    "decode_image",
    "read_errors",
    "read_image",
    "read_image_header",
]

#: The largest decoded image accepted, in bytes (256 MiB, a 9000 x 9000 colour image).
#: Read at every call; raise it (``kornia_tpose.training.data.image_files.MAX_IMAGE_BYTES =
#: 2**30``) for larger images.
MAX_IMAGE_BYTES = 2**28

_PNG_CHANNELS = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}  # colour type -> channels (palette: RGB)
# JPEG frame headers: SOF0-SOF15 but DHT (C4), JPG (C8) and DAC (CC).
_JPEG_FRAMES = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
_NETPBM = {b"P1": (1, False), b"P2": (1, True), b"P3": (3, True), b"P4": (1, False),
           b"P5": (1, True), b"P6": (3, True), b"Pf": (1, False), b"PF": (3, False)}
_NETPBM_HEADER = 4096  # bytes searched for a Netpbm header's numbers
_PREFIX = 1 << 16  # bytes check_image_file reads before it reads the whole file
_FIRST = 1 << 12  # bytes it reads first (most headers lie in them)
_MAX_BITS = 16  # bits per sample accepted (8 or 16; float images are 32)


class _Short(Exception):
    """The header runs past the end of the data."""


@dataclass(frozen=True)
class ImageHeader:
    """What an image file's header declares.

    Attributes:
        format: ``"png"``, ``"jpeg"``, ``"bmp"``, ``"webp"``, ``"tiff"`` or ``"netpbm"``.
        width: pixels per row, as stored (before an EXIF orientation is applied).
        height: rows, as stored.
        channels: samples per pixel in the file (1 grey, 3 colour, 2 or 4 with alpha).
        bits: bits per sample (8 for most files; 16 for 16-bit PNG, TIFF or PGM; 32 for
            PFM or float TIFF).
    """

    format: str
    width: int
    height: int
    channels: int
    bits: int

    @property
    def decoded_bytes(self) -> int:
        """An upper bound of the memory decoding takes, ``W * H * max(C, 3) * ceil(bits/8)``.

        OpenCV's colour image is 3 channels of 8 bits; a decoder may hold the file's
        samples at their own depth on the way.
        """
        return self.width * self.height * max(self.channels, 3) * max(1, -(-self.bits // 8))


def _unpack(fmt: str, raw: bytes, offset: int) -> tuple[int, ...]:
    if offset < 0 or offset + struct.calcsize(fmt) > len(raw):
        raise _Short
    return struct.unpack_from(fmt, raw, offset)


def _png(raw: bytes) -> ImageHeader:
    length, kind = _unpack(">I4s", raw, 8)
    if kind != b"IHDR" or length < 13:
        raise ValueError("a PNG file whose first chunk is not its header (IHDR)")
    width, height, bits, colour = _unpack(">IIBB", raw, 16)
    if colour not in _PNG_CHANNELS:
        raise ValueError(f"a PNG header with the unknown colour type {colour}")
    return ImageHeader("png", width, height, _PNG_CHANNELS[colour], 8 if colour == 3 else bits)


def _jpeg(raw: bytes) -> ImageHeader:
    pos = 2
    while True:
        if _unpack("B", raw, pos)[0] != 0xFF:
            raise ValueError(f"a JPEG file with no segment marker at byte {pos}")
        while _unpack("B", raw, pos + 1)[0] == 0xFF:  # fill bytes
            pos += 1
        marker = _unpack("B", raw, pos + 1)[0]
        pos += 2
        if marker == 0x01 or 0xD0 <= marker <= 0xD8:  # no length
            continue
        if marker in (0xD9, 0xDA):
            raise ValueError("a JPEG file whose image data comes before its frame header")
        (length,) = _unpack(">H", raw, pos)
        if marker in _JPEG_FRAMES:
            bits, height, width, channels = _unpack(">BHHB", raw, pos + 2)
            return ImageHeader("jpeg", width, height, channels, bits)
        if length < 2:
            raise ValueError(f"a JPEG segment of length {length} at byte {pos}")
        pos += length


def _bmp(raw: bytes) -> ImageHeader:
    (size,) = _unpack("<I", raw, 14)
    if size == 12:  # OS/2 BITMAPCOREHEADER
        width, height, _, bpp = _unpack("<HHHH", raw, 18)
    else:
        width, height, _, bpp = _unpack("<iiHH", raw, 18)
    return ImageHeader("bmp", abs(width), abs(height), 4 if bpp == 32 else 3, 8)


def _webp(raw: bytes) -> ImageHeader:
    (kind,) = _unpack("4s", raw, 12)
    if kind == b"VP8 ":
        if _unpack("3s", raw, 23)[0] != b"\x9d\x01\x2a":
            raise ValueError("a lossy WebP file without the VP8 start code")
        width, height = _unpack("<HH", raw, 26)
        return ImageHeader("webp", width & 0x3FFF, height & 0x3FFF, 4, 8)
    if kind == b"VP8L":
        (bits,) = _unpack("<I", raw, 21)
        return ImageHeader("webp", (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1, 4, 8)
    if kind == b"VP8X":
        w0, w1, w2, h0, h1, h2 = _unpack("6B", raw, 24)
        return ImageHeader("webp", 1 + (w0 | w1 << 8 | w2 << 16),
                           1 + (h0 | h1 << 8 | h2 << 16), 4, 8)
    raise ValueError(f"a WebP file with the unknown chunk {kind!r}")


def _tiff(raw: bytes) -> ImageHeader:
    order = "<" if raw[:2] == b"II" else ">"
    (magic,) = _unpack(order + "H", raw, 2)
    if magic != 42:
        raise ValueError("a BigTIFF file (not read here)")
    (ifd,) = _unpack(order + "I", raw, 4)
    (count,) = _unpack(order + "H", raw, ifd)
    tags: dict[int, int] = {}
    sizes = {1: 1, 3: 2, 4: 4, 16: 8}  # BYTE, SHORT, LONG, LONG8 (first value only)
    for k in range(count):
        tag, kind, n = _unpack(order + "HHI", raw, ifd + 2 + 12 * k)
        if tag not in (256, 257, 258, 277) or kind not in sizes or n < 1:
            continue
        at = ifd + 2 + 12 * k + 8
        if sizes[kind] * n > 4:  # the values lie elsewhere; the first one is enough
            (at,) = _unpack(order + "I", raw, at)
        fmt = {1: "B", 3: "H", 4: "I", 16: "Q"}[kind]
        tags[tag] = _unpack(order + fmt, raw, at)[0]
    if 256 not in tags or 257 not in tags:
        raise ValueError("a TIFF file whose first image has no width or height")
    return ImageHeader("tiff", tags[256], tags[257], tags.get(277, 1), tags.get(258, 1))


def _netpbm(raw: bytes) -> ImageHeader:
    channels, has_max = _NETPBM[raw[:2]]
    wanted = 3 if has_max else 2  # width, height (and the largest value)
    # The header: numbers separated by whitespace or comments, after the magic number.
    head = raw[2:2 + _NETPBM_HEADER]
    numbers = [t for t in re.findall(rb"#[^\n]*|[^\s#]+", head) if not t.startswith(b"#")]
    if len(numbers) < wanted:
        if len(raw) <= 2 + _NETPBM_HEADER:
            raise _Short
        raise ValueError(f"a Netpbm header longer than {_NETPBM_HEADER} bytes")
    if not all(t.isdigit() for t in numbers[:wanted]):
        raise ValueError(f"a Netpbm header whose sizes are not whole numbers: "
                         f"{[t.decode('latin-1') for t in numbers[:wanted]]}")
    width, height = int(numbers[0]), int(numbers[1])
    bits = 32 if not has_max and raw[1:2] in (b"f", b"F") else 8
    if has_max and int(numbers[2]) > 255:
        bits = 16
    return ImageHeader("netpbm", width, height, channels, bits)


def read_image_header(raw: bytes) -> ImageHeader:
    """Read the size an image file declares, without decoding it.

    Args:
        raw: the file's bytes (or its first bytes: the header must be in them).

    Returns:
        The :class:`ImageHeader`.

    Raises:
        ValueError: for a format not read here, a header cut short, malformed, or
            declaring a width or height of 0.

    Example:
        >>> import cv2, numpy as np
        >>> ok, png = cv2.imencode(".png", np.zeros((20, 30, 3), np.uint8))
        >>> read_image_header(png.tobytes())
        ImageHeader(format='png', width=30, height=20, channels=3, bits=8)
    """
    raw = bytes(raw)
    try:
        return _header(raw)
    except _Short as short:
        raise ValueError(f"a {short.args[0]} header cut short (a truncated file of "
                         f"{len(raw)} bytes)") from None


def _header(raw: bytes) -> ImageHeader:
    """:func:`read_image_header`, raising :class:`_Short` (the format) when cut short."""
    if raw.startswith(b"\x89PNG\r\n\x1a\n"):
        parse = _png
    elif raw.startswith(b"\xff\xd8"):
        parse = _jpeg
    elif raw.startswith(b"BM"):
        parse = _bmp
    elif raw.startswith(b"RIFF") and raw[8:12] == b"WEBP":
        parse = _webp
    elif raw[:4] in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"):
        parse = _tiff
    elif raw[:2] in _NETPBM:
        parse = _netpbm
    else:
        raise ValueError("not a PNG, JPEG, BMP, WebP, TIFF or Netpbm image (the formats "
                         "whose size is checked before decoding)")
    try:
        header = parse(raw)
    except _Short:
        raise _Short(parse.__name__[1:].upper()) from None
    if header.width <= 0 or header.height <= 0:
        raise ValueError(f"a {header.format.upper()} header declaring {header.width} x "
                         f"{header.height} pixels")
    return header


def decode_image(raw: bytes, source: str, max_bytes: int | None = None) -> np.ndarray:
    """Decode an image file's bytes with OpenCV, after checking the size its header declares.

    Args:
        raw: the file's bytes.
        source: what the messages start with (the file, or the file and the entry).
        max_bytes: the largest decoded size accepted; :data:`MAX_IMAGE_BYTES` when ``None``.

    Returns:
        ``(H, W, 3)`` ``uint8`` in OpenCV's BGR order (``cv2.IMREAD_COLOR``), with the
        file's EXIF orientation applied (as ``cv2.imread`` does; see the module).

    Raises:
        ValueError: ``"{source}: ..."`` for an empty file, a header that cannot be read,
            an image larger than ``max_bytes``, a floating-point image (more than 16
            bits per sample) or data OpenCV does not decode.
    """
    _checked_header(raw, source, max_bytes)
    logging = cv2.utils.logging
    level = logging.getLogLevel()
    logging.setLogLevel(logging.LOG_LEVEL_SILENT)  # our message replaces OpenCV's
    try:
        image = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR)
    except cv2.error:
        image = None
    finally:
        logging.setLogLevel(level)
    if image is None or image.size == 0:
        raise ValueError(f"{source}: not an image OpenCV decodes (truncated?)")
    return image


def _checked_header(raw: bytes, source: str, max_bytes: int | None) -> ImageHeader:
    limit = MAX_IMAGE_BYTES if max_bytes is None else max_bytes
    if not raw:
        raise ValueError(f"{source}: an empty file")
    try:
        header = read_image_header(raw)
    except ValueError as error:
        raise ValueError(f"{source}: {error}") from None
    if header.decoded_bytes > limit:
        raise ValueError(
            f"{source}: the {header.format.upper()} header declares {header.width} x "
            f"{header.height} pixels, {header.channels} channel(s) of {header.bits} bits: "
            f"{header.decoded_bytes} bytes decoded, more than the {limit} allowed "
            f"(kornia_tpose.training.data.image_files.MAX_IMAGE_BYTES); not decoded"
        )
    if header.bits > _MAX_BITS:
        kind = ("floating-point" if header.format == "netpbm"
                else "floating-point (or 32-bit integer)")
        raise ValueError(
            f"{source}: the {header.format.upper()} header declares {header.bits}-bit "
            f"{kind} samples; expected an image of 8 or 16 bits per sample (OpenCV's "
            "colour decoding would cast the values to 8 bits without scaling them); "
            "convert it to an 8- or 16-bit PNG"
        )
    return header


@contextmanager
def read_errors(source: str) -> Iterator[None]:
    """Report a file that cannot be read, inside the block, in one line naming ``source``.

    Args:
        source: what the messages start with (the file, or where it was named).

    Raises:
        FileNotFoundError: ``"{source}: no such file"`` when the file is missing.
        OSError: ``"{source}: {reason}"`` when it cannot be read otherwise.

    Example:
        >>> from pathlib import Path
        >>> with read_errors("sample 3"):
        ...     Path("/no/such/file.png").read_bytes()
        Traceback (most recent call last):
        ...
        FileNotFoundError: sample 3: no such file
    """
    try:
        yield
    except FileNotFoundError:
        raise FileNotFoundError(f"{source}: no such file") from None
    except OSError as error:
        raise OSError(f"{source}: {error.strerror or error}") from None


def check_image_file(path: str | Path, source: str, max_bytes: int | None = None) -> ImageHeader:
    """Check an image file's header (format and size) without decoding it.

    Reads the file's first 4 KiB, then its first 64 KiB, then all of it, as far as the
    header lies (a JPEG after large metadata, a TIFF whose directory follows its
    pixels). For a reader that checks every file of a data set before it decodes any.

    Args:
        path: the file.
        source: what the messages start with.
        max_bytes: as for :func:`decode_image`.

    Returns:
        The :class:`ImageHeader`.

    Raises:
        OSError: when the file cannot be read (``FileNotFoundError`` when it is missing).
        ValueError: as :func:`decode_image` for the header.
    """
    path = Path(path)
    with read_errors(source), path.open("rb") as handle:
        raw = b""
        for size in (_FIRST, _PREFIX - _FIRST, -1):  # -1: the rest of the file
            more = handle.read(size)
            raw += more
            try:
                _header(raw)
            except _Short:
                if more:
                    continue
            except ValueError:
                pass  # reported below with the source
            break
    return _checked_header(raw, source, max_bytes)


def read_image(path: str | Path, max_bytes: int | None = None) -> np.ndarray:
    """Read an image file with :func:`decode_image` (messages start with the path).

    Args:
        path: the image file.
        max_bytes: the largest decoded size accepted; :data:`MAX_IMAGE_BYTES` when ``None``.

    Returns:
        ``(H, W, 3)`` ``uint8`` in OpenCV's BGR order (see :func:`decode_image`).

    Raises:
        FileNotFoundError: when the file does not exist.
        OSError: when it cannot be read.
        ValueError: see :func:`decode_image`.
    """
    path = Path(path)
    with read_errors(str(path)):
        raw = path.read_bytes()
    return decode_image(raw, str(path), max_bytes)
