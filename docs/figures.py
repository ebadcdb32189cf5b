"""Regenerate the rendered figures of the documentation (needs anny and matplotlib).

    python docs/figures.py body_shapes     # docs/_static/body_anny_shapes.png

Each figure is drawn with the library's own renderer (``render_mesh``, Lambertian
shading, a weak-perspective camera from the front) and laid out with matplotlib, with
labels in words and at a size that stays readable when the page scales the image
down to its text width.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

STATIC = Path(__file__).resolve().parent / "_static"

#: (beta index, value, what the value is in Anny's terms), one panel each after the mean.
SHAPES = (
    (0, -1.0, "gender -1", "male"),
    (0, 1.0, "gender +1", "female"),
    (1, 2.0 / 3.0, "age +2/3", "old (Anny's oldest)"),
    (2, 1.0, "muscle +1", "most muscular"),
    (3, 1.0, "weight +1", "heaviest"),
    (4, -1.0, "height -1", "shortest"),
    (5, 1.0, "proportions +1", "uncommon proportions"),
)


def _render_front(body, betas: torch.Tensor, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Grey shaded renders ``(B, size, size, 3)`` and masks, one common scale, feet aligned."""
    from kornia_tpose.geometry.camera import WeakPerspectiveCamera
    from kornia_tpose.render import Lighting, render_mesh

    n = betas.shape[0]
    with torch.no_grad():
        vertices = body(pose=torch.zeros(n, 24, 3), betas=betas).vertices
    # camera in front of the body (which faces +z), image y down: R = diag(1, -1, -1)
    rotation = torch.diag(torch.tensor([1.0, -1.0, -1.0])).expand(n, 3, 3)
    x, y = vertices[..., 0], -vertices[..., 1]
    half = 1.04 * 0.5 * max(float(x.max() - x.min()), float(y.max() - y.min()))
    scale = torch.full((n,), 1.0 / half)
    # one scale for all; centred in x, the lowest foot of all on one line near the bottom
    translation = torch.stack([torch.zeros(n), torch.full((n,), 0.96 - float(y.max()) / half)],
                              dim=-1)
    camera = WeakPerspectiveCamera(scale, translation, rotation.contiguous())
    colours = torch.full((n, vertices.shape[1], 3), 0.82)
    out = render_mesh(vertices, body.faces, camera, (size, size), vertex_colors=colours,
                      lighting=Lighting(direction=(0.3, -0.4, -1.0)))
    image = out.image.permute(0, 2, 3, 1).clamp(0, 1).numpy()
    mask = out.mask[:, 0].numpy() > 0
    return image, mask


def body_shapes(path: Path = STATIC / "body_anny_shapes.png", size: int = 360) -> Path:
    """Anny's mean shape and one beta at a time (the others zero), T-pose, one scale."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from kornia_tpose.body.anny import anny_body

    body = anny_body(progress=False)
    betas = torch.zeros(1 + len(SHAPES), body.num_betas)
    for row, (index, value, _, _) in enumerate(SHAPES, start=1):
        betas[row, index] = value
    images, masks = _render_front(body, betas, size)
    images[~masks] = 1.0  # white background
    titles = [("mean shape", "beta = 0")] + [(label, words) for _, _, label, words in SHAPES]
    columns = 4
    rows = -(-len(titles) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(2.6 * columns, 3.5 * rows),
                             squeeze=False, layout="constrained")
    for ax, image, (label, words) in zip(axes.flat, images, titles):
        ax.imshow(image)
        ax.set_title(f"{label}\n{words}", fontsize=15, linespacing=1.3)
    for ax in axes.flat:
        ax.set_axis_off()
    fig.suptitle("Anny's shape space: one beta at a time, the others 0 (T-pose, one scale)",
                 fontsize=15)
    fig.savefig(path, dpi=100, facecolor="white")
    plt.close(fig)
    return path


FIGURES = {"body_shapes": body_shapes}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="+", choices=sorted(FIGURES), help="figures to draw")
    args = parser.parse_args(argv)
    for name in args.names:
        print(f"wrote {FIGURES[name]()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
