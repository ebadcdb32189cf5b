"""Reference checks of the metrics: Procrustes against scipy, segmentation against a count."""

from __future__ import annotations

import numpy as np
import torch

from kornia_tpose.metrics.procrustes import procrustes_align
from kornia_tpose.metrics.segmentation import segmentation_counts, segmentation_scores
from kornia_tpose.reference.registry import CheckResult, reference_check

__all__ = ["check_procrustes_vs_scipy", "check_segmentation_vs_count"]

_PROCRUSTES_TOL = 1e-9


@reference_check("procrustes_vs_scipy", cases=50, requires=("scipy",))
def check_procrustes_vs_scipy(seed: int, cases: int) -> CheckResult:
    """Similarity Procrustes against two independent scipy routes.

    Each case draws a source set (4 to 40 points, body-sized) and a target: a random
    similarity of the source plus noise of a random level (from none to pure noise),
    mirrored in a third of the cases so that the reflection fix matters. References
    (float64): (1) ``scipy.spatial.transform.Rotation.align_vectors`` (a proper
    rotation by construction) on the centred sets, with the optimal scale
    ``<Y, R X> / <X, X>`` and translation derived from it; compared on the aligned
    points. (2) ``scipy.spatial.procrustes``'s disparity (an orthogonal fit of the
    unit-norm sets) against our residual ``||aligned - Y||^2 / ||Y_c||^2``, in the
    cases where scipy's orthogonal optimum is a proper rotation. The figure is the
    worst absolute difference over all cases.
    """
    from scipy.linalg import orthogonal_procrustes
    from scipy.spatial import procrustes
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    worst, worst_what = 0.0, ""
    compared_disparity = 0
    for case in range(cases):
        n = int(rng.integers(4, 41))
        src = rng.normal(size=(n, 3)) * np.array([0.3, 0.8, 0.2])
        rot = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
        tgt = rng.uniform(0.3, 3.0) * src @ rot.T + rng.normal(size=3)
        tgt = tgt + rng.choice([0.0, 0.01, 0.1, 1.0]) * rng.normal(size=tgt.shape)
        if case % 3 == 2:
            tgt = tgt * np.array([-1.0, 1.0, 1.0])

        ours = procrustes_align(torch.from_numpy(src)[None], torch.from_numpy(tgt)[None])
        aligned = ours.aligned[0].numpy()

        xc, yc = src - src.mean(0), tgt - tgt.mean(0)
        ref_rot = Rotation.align_vectors(yc, xc)[0].as_matrix()
        ref_scale = float(np.sum(yc * (xc @ ref_rot.T)) / np.sum(xc * xc))
        ref_aligned = ref_scale * xc @ ref_rot.T + tgt.mean(0)
        err = float(np.abs(aligned - ref_aligned).max())
        if err > worst:
            worst, worst_what = err, f"case {case}: aligned points vs Rotation.align_vectors"

        orth, _ = orthogonal_procrustes(xc, yc)
        if np.linalg.det(orth) > 0:
            _, _, disparity = procrustes(tgt, src)
            ours_disparity = float(np.sum((aligned - tgt) ** 2) / np.sum(yc * yc))
            compared_disparity += 1
            err = abs(ours_disparity - disparity)
            if err > worst:
                worst, worst_what = err, f"case {case}: disparity vs scipy.spatial.procrustes"
    return CheckResult(
        name="procrustes_vs_scipy",
        cases=cases,
        agreement=worst,
        tolerance=f"<= {_PROCRUSTES_TOL:g}",
        passed=worst <= _PROCRUSTES_TOL,
        metric="max abs error (float64)",
        detail=(f"worst: {worst_what}; " if worst_what else "")
        + f"disparity compared in {compared_disparity} cases",
    )


def _count_loop(
    pred: np.ndarray, target: np.ndarray, classes: int, ignore: int | None
) -> tuple[list[int], list[int], list[int], int, int]:
    tp, fp, fn = [0] * classes, [0] * classes, [0] * classes
    correct = total = 0
    for p, t in zip(pred.ravel().tolist(), target.ravel().tolist()):
        if ignore is not None and t == ignore:
            continue
        total += 1
        if p == t:
            correct += 1
            tp[p] += 1
        else:
            fp[p] += 1
            fn[t] += 1
    return tp, fp, fn, correct, total


@reference_check("segmentation_vs_count", cases=20)
def check_segmentation_vs_count(seed: int, cases: int) -> CheckResult:
    """Segmentation counts and scores against a direct per-pixel Python count.

    Each case draws label images (1 to 3 images, 5 to 40 pixels a side, 2 or 7
    classes) as a ground truth of rectangular parts, a prediction that perturbs it
    (shifted parts and random label noise) and, in half of the cases, a band of
    ignored (255) target pixels. The per-class TP / FP / FN, the accuracy and the
    F1 (``2 tp / (2 tp + fp + fn)``, mean over present classes, background
    included) are recomputed by a plain loop over the pixels. The figure is the
    fraction of cases where every count agrees exactly and the scores to 1e-12.
    """
    rng = np.random.default_rng(seed)
    agree = 0
    worst_what = ""
    for case in range(cases):
        classes = int(rng.choice([2, 7]))
        b, h, w = int(rng.integers(1, 4)), int(rng.integers(5, 41)), int(rng.integers(5, 41))
        target = np.zeros((b, h, w), dtype=np.int64)
        for _ in range(int(rng.integers(1, 8))):
            y0, x0 = int(rng.integers(0, h)), int(rng.integers(0, w))
            target[:, y0 : y0 + int(rng.integers(1, h)), x0 : x0 + int(rng.integers(1, w))] = int(
                rng.integers(1, classes)
            )
        pred = np.roll(target, shift=int(rng.integers(-2, 3)), axis=2)
        noise = rng.random(pred.shape) < rng.uniform(0.0, 0.3)
        pred[noise] = rng.integers(0, classes, size=int(noise.sum()))
        ignore = None
        if case % 2 == 1:
            ignore = 255
            target[:, : int(rng.integers(1, h)) // 3] = 255
        counts = segmentation_counts(
            torch.from_numpy(pred), torch.from_numpy(target), classes, ignore_index=ignore
        )
        scores = segmentation_scores(
            torch.from_numpy(pred), torch.from_numpy(target), classes, ignore_index=ignore
        )
        tp, fp, fn, correct, total = _count_loop(pred, target, classes, ignore)
        f1s = [
            2 * tp[c] / (2 * tp[c] + fp[c] + fn[c])
            for c in range(classes)
            if 2 * tp[c] + fp[c] + fn[c] > 0
        ]
        same_counts = (
            counts.tp.tolist() == tp
            and counts.fp.tolist() == fp
            and counts.fn.tolist() == fn
            and int(counts.correct) == correct
            and int(counts.total) == total
        )
        same_scores = (
            abs(float(scores.accuracy) - correct / total) <= 1e-12
            and abs(float(scores.f1) - sum(f1s) / len(f1s)) <= 1e-12
        )
        if same_counts and same_scores:
            agree += 1
        elif not worst_what:
            worst_what = f"case {case}: counts {same_counts}, scores {same_scores}"
    agreement = agree / cases if cases else float("nan")
    return CheckResult(
        name="segmentation_vs_count",
        cases=cases,
        agreement=agreement,
        tolerance="== 1",
        passed=agree == cases,
        metric="fraction of cases agreeing",
        detail=f"first disagreement: {worst_what}" if worst_what else "",
    )
