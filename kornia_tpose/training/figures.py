"""Pictures of the demo, drawn with OpenCV: loss curves, mesh overlays, texture maps."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np
import torch

__all__ = ["to_bgr8", "draw_loss_curves", "overlay_masks", "save_image"]

_COLOURS = [(200, 60, 40), (40, 140, 40), (30, 30, 200), (160, 40, 160), (20, 150, 180),
            (90, 90, 90), (0, 120, 250), (180, 120, 0)]


def to_bgr8(image: torch.Tensor) -> np.ndarray:
    """``(3, H, W)`` RGB in ``[0, 1]`` to an ``(H, W, 3)`` uint8 BGR array."""
    rgb = image.detach().cpu().clamp(0, 1).permute(1, 2, 0).numpy()
    return np.ascontiguousarray((rgb[..., ::-1] * 255).round().astype(np.uint8))


def save_image(path: str | Path, image: np.ndarray, scale: int = 1) -> None:
    """Write ``image`` (uint8 BGR) as PNG, enlarged ``scale`` times (nearest)."""
    if scale > 1:
        image = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), image)


def draw_loss_curves(
    histories: Mapping[str, Mapping[str, Sequence[float]]], size: tuple[int, int] = (360, 480)
) -> np.ndarray:
    """One panel per run (``histories[run][term]`` per step), log10 of each term.

    Returns:
        A uint8 BGR image with the panels side by side, a legend per panel.
    """
    height, width = size
    panels = []
    for run, terms in histories.items():
        panel = np.full((height, width, 3), 255, np.uint8)
        left, right, top, bottom = 50, width - 10, 30, height - 30
        cv2.rectangle(panel, (left, top), (right, bottom), (0, 0, 0), 1)
        cv2.putText(panel, f"run {run}", (left, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1)
        logs = {}
        for name, values in terms.items():
            values = np.asarray(values, np.float64)  # NaN: the term did not run that step
            positive = values[values > 0]
            if len(values) > 1 and positive.size:
                logs[name] = np.log10(np.maximum(values, positive.min()))
        if logs:
            low = min(float(np.nanmin(v)) for v in logs.values())
            high = max(float(np.nanmax(v)) for v in logs.values())
            high = high if high > low else low + 1.0
            for i, (name, values) in enumerate(sorted(logs.items())):
                steps = np.linspace(left, right, len(values))
                ys = bottom - (values - low) / (high - low) * (bottom - top)
                ran = np.isfinite(ys)
                pts = np.stack([steps[ran], ys[ran]], -1).round().astype(np.int32)
                colour = _COLOURS[i % len(_COLOURS)]
                cv2.polylines(panel, [pts], False, colour, 1, cv2.LINE_AA)
                cv2.putText(panel, name, (left + 5, top + 15 + 14 * i), cv2.FONT_HERSHEY_SIMPLEX,
                            0.4, colour, 1)
            for value, label in ((low, f"1e{low:.1f}"), (high, f"1e{high:.1f}")):
                y = int(round(bottom - (value - low) / (high - low) * (bottom - top)))
                cv2.putText(panel, label, (2, y + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1)
        cv2.putText(panel, "step", (right - 40, height - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    (0, 0, 0), 1)
        panels.append(panel)
    if not panels:
        return np.full((height, width, 3), 255, np.uint8)
    return np.concatenate(panels, axis=1)


def overlay_masks(
    image: np.ndarray, masks: Sequence[np.ndarray], labels: Sequence[str]
) -> np.ndarray:
    """The image, then one copy per mask with the mask tinted and its outline drawn."""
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
