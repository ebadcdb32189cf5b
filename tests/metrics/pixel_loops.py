"""The slow, obviously correct pixel counts the segmentation tests compare with."""


def loop_counts(pred, target, classes, ignore=None, ignored_correct=False):
    """Per-class tp / fp / fn, correct and total, pixel by pixel in Python ints.

    Pixels whose target is ``ignore`` are skipped, or (``ignored_correct``) counted as
    correct for the accuracy only.
    """
    tp, fp, fn = [0] * classes, [0] * classes, [0] * classes
    correct = total = 0
    for p_img, t_img in zip(pred.tolist(), target.tolist()):
        for p_row, t_row in zip(p_img, t_img):
            for p, t in zip(p_row, t_row):
                if ignore is not None and t == ignore:
                    if ignored_correct:
                        correct += 1
                        total += 1
                    continue
                total += 1
                if p == t:
                    correct += 1
                    tp[p] += 1
                else:
                    fp[p] += 1
                    fn[t] += 1
    return tp, fp, fn, correct, total
