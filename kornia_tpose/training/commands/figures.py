"""Pictures of the demo and of ``fit``: loss curves (matplotlib) and mesh overlays (OpenCV).

Images are written with :func:`kornia_tpose.render.io.save_image` and converted with
:func:`kornia_tpose.render.io.image_to_uint8`, the library's one writer and one
conversion. The loss curves are drawn with matplotlib (a dependency of the package;
``pip install matplotlib`` where it was installed without its dependencies), imported
when they are drawn and never through ``pyplot``, so the caller's matplotlib backend
and figures are left alone.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "draw_loss_curves", "figure_to_image", "loss_curves_figure", "overlay_masks",
    "overlays_figure", "require_matplotlib", "texture_maps_figure",
]

_COLOURS = [(200, 60, 40), (40, 140, 40), (30, 30, 200), (160, 40, 160), (20, 150, 180),
            (90, 90, 90), (0, 120, 250), (180, 120, 0)]

#: What to tell a user without matplotlib.
MATPLOTLIB_HINT = "pip install matplotlib"


def require_matplotlib() -> None:
    """Raise a clear ``ImportError`` now if the loss curves could not be drawn later.

    ``kornia-tpose demo`` and ``fit`` call it before they start, rather than failing
    after the work is done.

    Raises:
        ImportError: when matplotlib is not installed (the message says how to install
            it).
    """
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise ImportError(f"the loss curves are drawn with matplotlib, which is not "
                          f"installed: {MATPLOTLIB_HINT}") from None


def _run_title(run: str) -> str:
    return f"run ({run})" if len(run) == 1 else run


def loss_curves_figure(
    histories: Mapping[str, Mapping[str, Sequence[float]]], size: tuple[int, int] = (360, 480)
) -> Figure:
    """The loss curves as a matplotlib ``Figure``: one panel per run, one line per term.

    ``histories[run][term]`` is the term's value at each step. Each panel plots every
    term against the step on a logarithmic loss axis (labelled, with ticks); a term
    keeps one colour in every panel, and one legend below the panels names them.
    Steps where a term is 0 or negative are left out of its line (a log axis cannot
    show them); a term with no positive value is listed in the legend as not shown.

    Args:
        histories: per run, per term, the values per step.
        size: ``(height, width)`` of one panel, in pixels (at 100 dpi).

    Raises:
        ImportError: without matplotlib (see :func:`require_matplotlib`).
    """
    require_matplotlib()
    from matplotlib.figure import Figure

    height, width = size
    terms = sorted({name for run in histories.values() for name in run})
    palette = [f"C{i}" for i in range(10)] + ["black", "olive", "navy", "maroon"]
    colour = {name: palette[i % len(palette)] for i, name in enumerate(terms)}
    runs = list(histories) or ["(no run)"]
    legend_rows = max(1, math.ceil(len(terms) / 4))
    figure = Figure(figsize=(width * len(runs) / 100, (height + 24 * legend_rows) / 100),
                    dpi=100, layout="constrained")
    axes = figure.subplots(1, len(runs), squeeze=False)[0]
    shown: set[str] = set()
    for ax, run in zip(axes, runs):
        for name, values in sorted(histories.get(run, {}).items()):
            values = np.asarray(values, np.float64)
            steps = np.arange(1, len(values) + 1)
            positive = values > 0
            if positive.any():
                ax.plot(steps, np.where(positive, values, np.nan), color=colour[name], lw=1.2)
                shown.add(name)
        ax.set_yscale("log")
        ax.set_xlabel("step")
        ax.set_ylabel("loss (log scale)")
        ax.set_title(_run_title(run))
        ax.grid(True, which="major", alpha=0.3)
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=colour[name], lw=2) for name in terms]
    labels = [name if name in shown else f"{name} (no positive value: not shown)"
              for name in terms]
    if handles:
        figure.legend(handles, labels, loc="outside lower center", ncols=min(4, len(terms)),
                      frameon=False)
    return figure


def draw_loss_curves(
    histories: Mapping[str, Mapping[str, Sequence[float]]], size: tuple[int, int] = (360, 480)
) -> np.ndarray:
    """:func:`loss_curves_figure` drawn into an image (to save with ``save_image``).

    Args:
        histories: per run, per term, the values per step (see
            :func:`loss_curves_figure`).
        size: ``(height, width)`` of one panel, in pixels (at 100 dpi).

    Returns:
        A ``uint8`` BGR image ``(H, W, 3)`` (OpenCV's layout, as
        :func:`~kornia_tpose.render.io.image_to_uint8` returns), the panels side by
        side and the legend below.

    Raises:
        ImportError: without matplotlib (see :func:`require_matplotlib`).
    """
    return figure_to_image(loss_curves_figure(histories, size))


def figure_to_image(figure: Figure) -> np.ndarray:
    """A matplotlib ``Figure`` rendered (Agg) into a ``uint8`` BGR image ``(H, W, 3)``.

    Args:
        figure: the figure (as :func:`loss_curves_figure` returns); it is drawn on
            a new Agg canvas, the caller's backend is left alone.

    Returns:
        The ``uint8`` BGR image ``(H, W, 3)``, the figure's size in pixels.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(figure)
    canvas.draw()
    rgba = np.asarray(canvas.buffer_rgba())
    return np.ascontiguousarray(rgba[..., 2::-1])


def _rgb(image: np.ndarray) -> np.ndarray:
    """BGR ``uint8`` (OpenCV's order, what ``image_to_uint8`` gives) to RGB for imshow."""
    return np.ascontiguousarray(image[..., ::-1])


def overlays_figure(
    images: Sequence[np.ndarray], masks: Mapping[str, Sequence[np.ndarray]],
    errors: Mapping[str, Sequence[float]], tile: float = 1.6,
) -> Figure:
    """Frames and the fitted meshes of each run over them, with each frame's error.

    Row ``i`` shows frame ``i``, then one panel per run: the run's mesh silhouette
    tinted over the frame, titled with the run's PA-MPJPE on that frame.

    Args:
        images: the frames, ``uint8`` BGR ``(H, W, 3)``.
        masks: per run, one bool ``(H, W)`` silhouette per frame.
        errors: per run, the PA-MPJPE (mm) of each frame.
        tile: the size of one panel, inches.

    Raises:
        ImportError: without matplotlib (see :func:`require_matplotlib`).
        ValueError: naming ``masks[run]`` and ``errors[run]``, when a run has not one
            mask and one error per frame.
    """
    require_matplotlib()
    from matplotlib.figure import Figure

    runs = list(masks)
    for run in runs:
        if len(masks[run]) != len(images) or len(errors[run]) != len(images):
            raise ValueError(f"masks[{run!r}], errors[{run!r}]: expected one per frame "
                             f"({len(images)}), got {len(masks[run])} and {len(errors[run])}")
    figure = Figure(figsize=(tile * (1 + len(runs)), tile * len(images) + 0.3), dpi=100,
                    layout="constrained")
    axes = figure.subplots(len(images), 1 + len(runs), squeeze=False)
    for i, image in enumerate(images):
        axes[i, 0].imshow(_rgb(image), interpolation="nearest")
        axes[i, 0].set_title(f"frame {i}", fontsize=8)
        # one colour per run, as overlay_masks gives them: the tiles after the frame
        tiles = overlay_masks(image, [masks[run][i] for run in runs], [""] * len(runs))
        width = image.shape[1]
        for k, run in enumerate(runs):
            tinted = tiles[:, (k + 1) * width:(k + 2) * width]
            axes[i, k + 1].imshow(_rgb(tinted), interpolation="nearest")
            axes[i, k + 1].set_title(f"({run}) {errors[run][i]:.0f} mm", fontsize=8)
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    figure.suptitle("fitted meshes over the frames, PA-MPJPE per frame", fontsize=9)
    return figure


def texture_maps_figure(
    rows: Mapping[str, Sequence[np.ndarray]], truth: np.ndarray | None = None,
    tile: float = 1.8,
) -> Figure:
    """Texture maps side by side: one row per run, one column per frame.

    Consistent maps along a row mean consistent poses across the frames; black texels
    were not seen. The subject's true texture, when given, is the first row.

    Args:
        rows: per label (e.g. ``"(a)"``), one ``uint8`` BGR map ``(R, R, 3)`` per frame.
        truth: the true texture, ``uint8`` BGR.
        tile: the size of one map, inches.

    Raises:
        ImportError: without matplotlib (see :func:`require_matplotlib`).
    """
    require_matplotlib()
    from matplotlib.figure import Figure

    columns = max([len(maps) for maps in rows.values()] + [1])
    labels = (["truth"] if truth is not None else []) + list(rows)
    figure = Figure(figsize=(tile * columns, tile * len(labels) + 0.3), dpi=100,
                    layout="constrained")
    axes = figure.subplots(len(labels), columns, squeeze=False)
    for r, label in enumerate(labels):
        maps = [truth] if label == "truth" and truth is not None else list(rows[label])
        for c in range(columns):
            ax = axes[r, c]
            ax.set_xticks([])
            ax.set_yticks([])
            if c < len(maps):
                ax.imshow(_rgb(maps[c]), interpolation="nearest")
                ax.set_title(f"{label}, frame {c}" if label != "truth" else "true texture",
                             fontsize=8)
            else:
                ax.set_axis_off()
    figure.suptitle("texture maps sampled at the fitted poses (black: not visible)",
                    fontsize=9)
    return figure


def overlay_masks(
    image: np.ndarray, masks: Sequence[np.ndarray], labels: Sequence[str]
) -> np.ndarray:
    """The image, then one copy per mask with the mask tinted and its outline drawn.

    Args:
        image: the frame, ``uint8`` BGR ``(H, W, 3)``.
        masks: the silhouettes, each ``(H, W)`` (bool, or numbers: non-zero is inside).
        labels: one label per mask, written in its tile's corner.

    Returns:
        The ``uint8`` BGR tiles side by side, ``(H, W * (1 + len(masks)), 3)``: the
        image, then one per mask (paired with ``labels`` in order).

    Raises:
        ValueError: naming ``labels``, when there is not one label per mask; naming
            ``image``, when it is not a ``uint8`` ``(H, W, 3)`` array; naming
            ``masks[i]``, when a mask is not ``(H, W)``.
    """
    if len(labels) != len(masks):
        raise ValueError(f"labels: expected one label per mask ({len(masks)}), got "
                         f"{len(labels)}")
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3 \
            or image.shape[2] != 3:
        got = (f"{image.dtype} {image.shape}" if isinstance(image, np.ndarray)
               else type(image).__name__)
        raise ValueError(f"image: expected a uint8 (H, W, 3) array, got {got}")
    for i, mask in enumerate(masks):
        if np.shape(mask) != image.shape[:2]:
            raise ValueError(f"masks[{i}]: expected the image's (H, W) = {image.shape[:2]}, "
                             f"got {np.shape(mask)}")
    tiles = [image]
    for i, (mask, label) in enumerate(zip(masks, labels)):
        colour = np.array(_COLOURS[i % len(_COLOURS)], np.float64)
        tile = image.astype(np.float64)
        m = mask.astype(bool)
        tile[m] = 0.5 * tile[m] + 0.5 * colour
        tile = tile.round().astype(np.uint8)
        contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL,
                                       cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(tile, contours, -1, tuple(int(c) for c in colour), 1)
        scale = max(image.shape[0] / 200.0, 0.25)
        cv2.putText(tile, label, (2, max(int(12 * scale), 8)), cv2.FONT_HERSHEY_SIMPLEX,
                    0.3 * math.ceil(scale * 2), (255, 255, 255), 1)
        tiles.append(tile)
    return np.concatenate(tiles, axis=1)
