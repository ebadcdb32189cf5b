"""Loss-curve pictures (matplotlib): axes labelled, one colour per term across panels."""

import sys

import numpy as np
import pytest

from kornia_tpose.training.commands import figures

pytest.importorskip("matplotlib")

HISTORIES = {
    "a": {"keypoints": [2.0, 1.0, 0.5], "adversarial": [0.7, 0.6, 0.65], "total": [2.7, 1.6, 1.1]},
    "b": {"keypoints": [2.0, 0.9, 0.4], "texture": [0.1, 0.05, 0.02], "total": [2.1, 1.0, 0.4]},
    "c": {"mesh": [0.0, 0.0, 0.0], "total": [1.0, 0.5, 0.25]},
}


def test_panels_axes_and_colours():
    figure = figures.loss_curves_figure(HISTORIES)
    axes = [ax for ax in figure.axes if ax.get_title()]
    assert [ax.get_title() for ax in axes] == ["run (a)", "run (b)", "run (c)"]
    colours = {}
    for ax, run in zip(axes, HISTORIES):
        assert ax.get_xlabel() == "step" and ax.get_ylabel() == "loss (log scale)"
        assert ax.get_yscale() == "log"
        assert len(ax.get_yticks()) >= 2 and len(ax.get_xticks()) >= 2
        plotted = [name for name, values in sorted(HISTORIES[run].items()) if max(values) > 0]
        assert len(ax.get_lines()) == len(plotted)
        for name, line in zip(plotted, ax.get_lines()):
            np.testing.assert_array_equal(line.get_ydata(), HISTORIES[run][name])
            np.testing.assert_array_equal(line.get_xdata(), [1, 2, 3])
            colours.setdefault(name, set()).add(line.get_color())
    # one colour per term in every panel, different terms different colours
    assert all(len(c) == 1 for c in colours.values())
    assert len({c.pop() for c in colours.values()}) == len(colours)
    (legend,) = figure.legends
    assert [t.get_text() for t in legend.get_texts()] == [
        "adversarial", "keypoints", "mesh (no positive value: not shown)", "texture", "total"]


def test_non_positive_steps_are_gaps():
    figure = figures.loss_curves_figure({"fit": {"term": [1.0, 0.0, -1.0, 0.5]}})
    (line,) = figure.axes[0].get_lines()
    np.testing.assert_array_equal(line.get_ydata(), [1.0, np.nan, np.nan, 0.5])


def test_draw_loss_curves_is_a_bgr_image_of_the_panels():
    image = figures.draw_loss_curves(HISTORIES, size=(300, 400))
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    assert image.shape[1] == 3 * 400 and image.shape[0] >= 300
    assert (image == 255).all(-1).mean() > 0.5  # a white figure, with something drawn
    assert (image < 128).any()
    # a pure-red line on white has its high byte in the last (red) channel: BGR
    red = figures.draw_loss_curves({"x": {"t": [1.0, 1.0]}}, size=(200, 200))
    line = red[(red[..., 2] > 200) & (red[..., 0] < 100) & (red[..., 1] < 160)]
    blue = red[(red[..., 0] > 150) & (red[..., 2] < 100)]  # C0 is blue: must show as blue
    assert len(blue) > 0 and len(line) == 0


def test_without_matplotlib_the_error_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib raises
    with pytest.raises(ImportError, match=r"matplotlib, which is not installed: pip install "
                                          r"matplotlib"):
        figures.require_matplotlib()
    with pytest.raises(ImportError, match="pip install matplotlib"):
        figures.draw_loss_curves(HISTORIES)


def test_a_term_that_did_not_run_leaves_a_gap():
    figure = figures.loss_curves_figure({"b": {"texture": [float("nan"), 0.5, 0.25]}})
    (line,) = [ax for ax in figure.axes if ax.get_title()][0].get_lines()
    y = np.asarray(line.get_ydata(), np.float64)
    assert np.isnan(y[0]) and np.allclose(y[1:], [0.5, 0.25])


def _frames(count, size=12):
    g = np.random.default_rng(0)
    return [g.integers(0, 256, (size, size, 3), dtype=np.uint8) for _ in range(count)]


def test_overlays_figure_titles_each_frame_with_its_error():
    images = _frames(3)
    masks = {r: [np.eye(12, dtype=bool)] * 3 for r in "abc"}
    errors = {"a": [10.0, 20.0, 30.0], "b": [1.0, 2.0, 3.0], "c": [0.4, 0.5, 0.6]}
    figure = figures.overlays_figure(images, masks, errors)
    titles = [ax.get_title() for ax in figure.axes]
    assert titles[:4] == ["frame 0", "(a) 10 mm", "(b) 1 mm", "(c) 0 mm"]
    assert "(a) 30 mm" in titles
    # the frame is shown as RGB: imshow gets the BGR image reversed
    shown = figure.axes[0].get_images()[0].get_array()
    assert np.array_equal(np.asarray(shown), images[0][..., ::-1])
    image = figures.figure_to_image(figure)
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    with pytest.raises(ValueError, match=r"masks\['a'\], errors\['a'\]: expected one per frame"):
        figures.overlays_figure(images, {"a": masks["a"][:2]}, {"a": errors["a"]})


def test_texture_maps_figure_has_a_row_per_run_and_the_truth_first():
    maps = {"(a)": _frames(2, 8), "(b)": _frames(3, 8)}
    figure = figures.texture_maps_figure(maps, truth=_frames(1, 8)[0])
    titles = [ax.get_title() for ax in figure.axes]
    assert titles[0] == "true texture"
    assert "(a), frame 1" in titles and "(b), frame 2" in titles and "(a), frame 2" not in titles
