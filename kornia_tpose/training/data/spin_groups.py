"""Which images of a SPIN ``.npz`` are frames of one clip: the consistency terms' groups.

Texture and shape consistency compare the frames of one person (paper §3.5), so a
group must never hold two people. SPIN's files say nothing about clips; their image
paths do, for the data sets that are videos, as SPIN's preprocessing writes them:

* **Human3.6M**: ``images/S9_Walking_1.54138969_000051.jpg``, every frame of every
  subject, action and camera in one folder; the clip is ``S9_Walking_1.54138969``
  (subject, action, camera) and the number after it the frame;
* **MPI-INF-3DHP**: ``S1/Seq1/imageFrames/video_0/frame_000051.jpg``, one folder per
  camera's video of one person; the number is the frame (the entries come in the
  order ``glob`` listed the folder, which is not the frames' order).

Photo collections (COCO, MPII, LSP) keep thousands of different people in one folder,
and 3DPW several people per sequence folder: there, grouping by folder would compare
the textures of different people. :func:`spin_groups` therefore groups by what it
recognises (``"auto"``), by folder only when asked (``"folder"``, which refuses a
folder listing an image twice: several people), or not at all (``"image"``); a
user's own layout is a function of the image name.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import PurePosixPath
from typing import Literal

from kornia_tpose.core.check import is_index
from kornia_tpose.core.display import dataclass_repr
from kornia_tpose.training.data.dataset import group_id

__all__ = ["GroupRule", "ImageGroups", "spin_groups"]

#: How :func:`spin_groups` finds the clips: ``"auto"``, ``"folder"``, ``"image"``, or a
#: function of an image name (``imgname``) returning its ``(group, frame)``.
GroupRule = Literal["auto", "folder", "image"] | Callable[[str], tuple[int | str, int]]

# S9_Walking_1.54138969_000051.jpg: subject, action (spaces made "_"), camera, frame
_H36M = re.compile(r"(?P<clip>S\d+_.+\.\d+)_(?P<frame>\d+)\.\w+")
_MPI_FRAME = re.compile(r"frame_(?P<frame>\d+)\.\w+")
_MPI_VIDEO = re.compile(r"video_\d+")
_NUMBER = re.compile(r"(\d+)\.\w+$")  # the frame number ending a file name


@dataclass(frozen=True, repr=False)
class ImageGroups:
    """The group and frame of every image of a file (see :func:`spin_groups`).

    Attributes:
        groups: the group id of every image (an integer, or a clip name), what
            :class:`~kornia_tpose.training.data.sampler.GroupBatchSampler` takes.
        frames: the order of every image within its group (``0, 1, ...``).
        rule: what the groups are, in words (for a summary or a log).
    """

    __repr__ = dataclass_repr

    groups: list[int | str]
    frames: list[int]
    rule: str


def _ranks(groups: Sequence, keys: Sequence) -> list[int]:
    """Each image's rank within its group when sorted by ``keys`` (stable)."""
    members: dict = {}
    for i, g in enumerate(groups):
        members.setdefault(g, []).append(i)
    frames = [0] * len(groups)
    for indices in members.values():
        for rank, i in enumerate(sorted(indices, key=lambda i: keys[i])):
            frames[i] = rank
    return frames


def _alone(name: str, index: int) -> str:
    """The clip name of an image that is a group of its own (entry ``index``)."""
    return f"{name}#{index}"


def _refuse_repeats(names: Sequence[str], groups: Sequence, rule: str, source: str) -> None:
    first: dict = {}
    for i, (name, g) in enumerate(zip(names, groups, strict=True)):
        j = first.setdefault((g, PurePosixPath(name).name), i)
        if j != i:
            raise ValueError(
                f"{source}groups={rule!r}: entries {j} and {i} list the image {name!r} twice "
                "in one group: several people in one clip, whose textures the consistency "
                "terms would compare; give the file a 'group' field (one id per person and "
                "clip) or pass groups='image'")


def _auto(names: Sequence[str]) -> tuple[list[str], list[int], str]:
    keys, numbers, kinds = [], [], set()
    for i, name in enumerate(names):
        path = PurePosixPath(name)
        folder = path.parent.as_posix()
        h36m = _H36M.fullmatch(path.name)
        mpi = _MPI_FRAME.fullmatch(path.name)
        if h36m:
            key, number = f"{folder}/{h36m['clip']}", int(h36m["frame"])
            kinds.add("Human3.6M clips (subject, action, camera)")
        elif mpi and _MPI_VIDEO.fullmatch(path.parent.name) \
                and path.parent.parent.name == "imageFrames":
            key, number = folder, int(mpi["frame"])
            kinds.add("MPI-INF-3DHP videos (one folder each)")
        else:
            key, number = _alone(name, i), 0
            kinds.add("")  # an image alone
        keys.append(key)
        numbers.append(number)
    parts = sorted(kinds - {""})
    if "" in kinds:
        parts.append("every other image alone" if parts
                     else "every image alone (no clip layout recognised)")
    return keys, _ranks(keys, numbers), "; ".join(parts)


def _folder(names: Sequence[str]) -> tuple[list[str], list[int], str]:
    groups = [PurePosixPath(n).parent.as_posix() for n in names]
    matches = [_NUMBER.search(PurePosixPath(n).name) for n in names]
    numbered = set(groups)
    for g, m in zip(groups, matches, strict=True):
        if m is None:
            numbered.discard(g)
    # frames by the number ending the file name where every image of the folder has
    # one, by file order otherwise
    keys = [(int(m[1]), i) if g in numbered else (0, i)
            for i, (g, m) in enumerate(zip(groups, matches, strict=True))]
    return groups, _ranks(groups, keys), "one clip per folder"


def _own(names: Sequence[str], rule: Callable, source: str) -> tuple[list, list[int], str]:
    groups, frames = [], []
    for i, name in enumerate(names):
        where = f"{source}groups({name!r}) (entry {i})"
        try:
            value = rule(name)
        except Exception as error:  # the user's function: say which image it failed on
            error.add_note(f"raised by {where}")
            raise
        if not (isinstance(value, tuple) and len(value) == 2):
            raise TypeError(f"{where}: expected a (group, frame) tuple, got {value!r}")
        group, frame = value
        group_id(group, f"{where}: the group")  # an integer or a clip name
        if not is_index(frame):  # a bool is no frame
            raise TypeError(f"{where}: the frame: expected an integer, got {frame!r}")
        groups.append(group if isinstance(group, str) else int(group))
        frames.append(int(frame))
    seen: dict = {}
    for i, key in enumerate(zip(groups, frames, strict=True)):
        j = seen.setdefault(key, i)
        if j != i:
            raise ValueError(f"{source}groups: entries {j} and {i} ({names[j]!r} and "
                             f"{names[i]!r}): expected each frame of a group once, got "
                             f"group {key[0]!r} frame {key[1]} twice")
    name = getattr(rule, "__name__", type(rule).__name__)
    return groups, _ranks(groups, frames), f"by {name}(imgname)"


def spin_groups(names: Sequence[str], groups: GroupRule = "auto", *,
                namespace: str | None = None, source: str = "") -> ImageGroups:
    """The group and frame of every image, from the image names (see the module).

    Args:
        names: the image paths (SPIN's ``imgname``, relative; a backslash is read as
            ``/``, as Windows' ``os.path.join`` wrote them).
        groups: ``"auto"``: Human3.6M's and MPI-INF-3DHP's clips where the names follow
            SPIN's layout of them, every other image a group of its own; ``"folder"``:
            every folder one clip (one person), frames ordered by the number ending
            the file names when each name of the folder ends in one (file order
            otherwise); ``"image"``: every image a group of its own; or a function
            ``groups(name) -> (group, frame)`` with an integer or string group and an
            integer frame.
        namespace: ``None``: the groups are integers ``0, 1, ...`` numbering the clips
            in the order they first appear (a function's as it gives them); a string
            (the file's name): the groups are clip names ``"{namespace}:{clip}"`` (the
            clip's folder and name, ``"{imgname}#{entry}"`` for an image alone, or the
            function's group), so that the datasets of several files never share a
            group.
        source: a prefix for the messages (the file's name).

    Returns:
        The groups, the frames (``0, 1, ...`` within each group) and the rule in words.

    Raises:
        ValueError: for another ``groups`` string; with ``"auto"`` or ``"folder"``, for
            an image listed twice in one group (several people); with a function,
            for a ``(group, frame)`` given twice.
        TypeError: when a function's result is not an ``(int | str, int)`` tuple.

    Example:
        >>> names = ["images/S9_Walking_1.54138969_000006.jpg",
        ...          "images/S9_Walking_1.54138969_000001.jpg",
        ...          "images/S9_Walking_1.55011271_000001.jpg",
        ...          "train2014/COCO_train2014_000000000036.jpg"]
        >>> found = spin_groups(names)
        >>> found.groups, found.frames
        ([0, 0, 1, 2], [1, 0, 0, 0])
        >>> spin_groups(names, "folder").groups
        [0, 0, 0, 1]
        >>> for group in spin_groups(names[2:], namespace="mix.npz").groups:
        ...     print(group)
        mix.npz:images/S9_Walking_1.55011271
        mix.npz:train2014/COCO_train2014_000000000036.jpg#1
    """
    # "/"-separated, as SPIN's names are on Linux; os.path.join wrote "\\" on Windows
    names = [str(n).replace("\\", "/") for n in names]
    if callable(groups):
        found = _own(names, groups, source)
    elif groups == "auto":
        found = _auto(names)
    elif groups == "folder":
        found = _folder(names)
    elif groups == "image":
        found = ([_alone(n, i) for i, n in enumerate(names)], [0] * len(names),
                 "every image alone")
    else:
        raise ValueError(f"{source}groups: expected 'auto', 'folder', 'image' or a function "
                         f"of the image name returning (group, frame), got {groups!r}")
    clips, frames, rule = found
    if not callable(groups) and groups != "image":
        _refuse_repeats(names, clips, groups, source)
    if namespace is not None:
        return ImageGroups([f"{namespace}:{c}" for c in clips], frames, rule)
    if callable(groups):
        return ImageGroups(clips, frames, rule)
    ids: dict[str, int] = {}  # integers numbering the clips in order
    return ImageGroups([ids.setdefault(c, len(ids)) for c in clips], frames, rule)
