"""The metric classes as torchmetrics metrics: accumulation, state, devices, DDP, Lightning."""

import math
import os
import socket
import warnings

import numpy as np
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from scipy.spatial.transform import Rotation
from torchmetrics import Metric

from kornia_tpose.metrics import (
    MPJPE,
    NMPJPE,
    PAMPJPE,
    SegmentationAccuracy,
    SegmentationF1,
    SegmentationMetric,
    foreground_scores,
    mpjpe,
    n_mpjpe,
    pa_mpjpe,
    segmentation_scores,
)
from tests.conftest import DEVICES

JOINT_METRICS = [(MPJPE, mpjpe), (PAMPJPE, pa_mpjpe), (NMPJPE, n_mpjpe)]


def _batches(seed, sizes=(3, 1, 5), joints=14, dtype=torch.float64):
    """Targets and noisy, rotated, scaled, shifted predictions (metres)."""
    rng = np.random.default_rng(seed)
    out = []
    for size in sizes:
        gt = rng.normal(size=(size, joints, 3)) * 0.3
        rot = Rotation.random(size, random_state=int(rng.integers(1 << 31))).as_matrix()
        pred = rng.uniform(0.7, 1.4, (size, 1, 1)) * np.einsum("bij,bnj->bni", rot, gt)
        pred = pred + rng.normal(size=(size, 1, 3)) + 0.02 * rng.normal(size=pred.shape)
        out.append((torch.tensor(pred, dtype=dtype), torch.tensor(gt, dtype=dtype)))
    return out


def _pa_mpjpe_scipy(pred: np.ndarray, gt: np.ndarray) -> float:
    """Slow PA-MPJPE (mm): scipy's best proper rotation of the centred sets, optimal scale."""
    errors = []
    for x, y in zip(pred, gt):
        xc, yc = x - x.mean(0), y - y.mean(0)
        rot = Rotation.align_vectors(yc, xc)[0].as_matrix()
        scale = np.sum(yc * (xc @ rot.T)) / np.sum(xc * xc)
        aligned = scale * xc @ rot.T + y.mean(0)
        errors.append(np.mean(np.linalg.norm(aligned - y, axis=-1)))
    return 1000.0 * float(np.mean(errors))


def _mpjpe_loop(pred: np.ndarray, gt: np.ndarray, root: int | None) -> float:
    total = 0.0
    for x, y in zip(pred, gt):
        if root is not None:
            x, y = x - x[root], y - y[root]
        total += sum(math.dist(a, b) for a, b in zip(x, y)) / len(x)
    return 1000.0 * total / len(pred)


@pytest.mark.parametrize(("cls", "fn"), JOINT_METRICS)
def test_joint_metrics_are_torchmetrics_metrics(cls, fn):
    metric = cls(root=0)
    assert isinstance(metric, Metric)
    assert not metric.is_differentiable and metric.higher_is_better is False
    # the state: sums across processes, outside the state dict (checkpoints)
    assert metric._reductions["total"].__name__ == "dim_zero_sum"
    assert metric._reductions["count"].__name__ == "dim_zero_sum"
    assert metric.state_dict() == {}
    batches = _batches(0)
    for pred, gt in batches:
        metric.update(pred, gt)
    pred = torch.cat([p for p, _ in batches])
    gt = torch.cat([g for _, g in batches])
    torch.testing.assert_close(metric.compute(), fn(pred, gt, root=0))
    assert int(metric.count) == 9


def test_accumulated_pa_mpjpe_equals_scipy_procrustes():
    batches = _batches(1, sizes=(2, 4, 1, 3))
    metric = PAMPJPE()
    for pred, gt in batches:
        metric.update(pred, gt)
    pred = np.concatenate([p.numpy() for p, _ in batches])
    gt = np.concatenate([g.numpy() for _, g in batches])
    expected = _pa_mpjpe_scipy(pred, gt)
    assert 5.0 < expected < 40.0  # the noise of the draw: a real comparison, not 0
    assert abs(float(metric.compute()) - expected) < 1e-9


def test_accumulated_mpjpe_equals_a_loop():
    batches = _batches(2, sizes=(1, 2, 2))
    metric = MPJPE(root=3)
    for pred, gt in batches:
        metric(pred, gt)  # forward: the batch value, and the batch is accumulated
    pred = np.concatenate([p.numpy() for p, _ in batches])
    gt = np.concatenate([g.numpy() for _, g in batches])
    assert abs(float(metric.compute()) - _mpjpe_loop(pred, gt, root=3)) < 1e-9


def test_forward_returns_the_batch_value():
    (p1, g1), (p2, g2) = _batches(3, sizes=(2, 3))
    metric = NMPJPE()
    torch.testing.assert_close(metric(p1, g1), n_mpjpe(p1, g1))
    torch.testing.assert_close(metric(p2, g2), n_mpjpe(p2, g2))
    torch.testing.assert_close(metric.compute(), n_mpjpe(torch.cat([p1, p2]),
                                                         torch.cat([g1, g2])))


@pytest.mark.parametrize("cls", [MPJPE, PAMPJPE])
def test_forward_on_an_empty_batch_keeps_the_state(cls):
    # torchmetrics computes the batch's value on a state reset for it: the empty
    # batch's compute raised, and the samples before were lost (158.75 for 64.40)
    (p1, g1), (p2, g2) = _batches(4, sizes=(4, 3))
    empty = p1[:0]
    metric = cls()
    metric(p1, g1)
    assert math.isnan(float(metric(empty, empty)))
    metric(p2, g2)
    pred, gt = torch.cat([p1, p2]).numpy(), torch.cat([g1, g2]).numpy()
    want = (_mpjpe_loop(pred, gt, root=None) if cls is MPJPE
            else float(pa_mpjpe(torch.cat([p1, p2]), torch.cat([g1, g2]))))
    assert abs(float(metric.compute()) - want) < 1e-9
    with warnings.catch_warnings(), pytest.raises(
            ValueError, match="compute: expected at least one sample"):
        warnings.simplefilter("ignore")  # torchmetrics': compute before update
        cls().compute()  # an empty state is still no score


@pytest.mark.parametrize("cls", [SegmentationAccuracy, SegmentationMetric])
def test_forward_on_a_batch_without_a_counted_pixel_keeps_the_state(cls):
    generator = torch.Generator().manual_seed(5)
    pred, target = (torch.randint(0, 3, (2, 5, 5), generator=generator) for _ in range(2))
    metric = cls(num_classes=3, ignore_index=255)
    metric(pred, target)
    ignored = metric(pred, torch.full_like(target, 255))
    value = ignored if cls is SegmentationAccuracy else ignored.accuracy
    assert math.isnan(float(value))
    accuracy = metric.compute() if cls is SegmentationAccuracy else metric.compute().accuracy
    assert float(accuracy) == float((pred == target).double().mean())  # the pixel count


def test_no_copy_to_the_host_per_batch(monkeypatch):
    def refuse(self, *args, **kwargs):
        raise AssertionError("Tensor.cpu called in update")

    joint, seg = PAMPJPE(), SegmentationMetric()
    labels = torch.randint(0, 7, (2, 4, 4), generator=torch.Generator().manual_seed(0))
    monkeypatch.setattr(torch.Tensor, "cpu", refuse)
    for pred, gt in _batches(4):
        joint.update(pred, gt)
        seg.update(labels, labels.flip(-1))


def test_unknown_keyword_is_an_error():
    with pytest.raises(ValueError, match="Unexpected keyword arguments: `rot`"):
        MPJPE(rot=0)
    with pytest.raises(ValueError, match="Unexpected keyword arguments: `ignore`"):
        SegmentationF1(ignore=255)


@pytest.mark.parametrize("device", DEVICES)
def test_metrics_move_with_to(device):
    joint = PAMPJPE().to(device)
    seg = SegmentationF1(num_classes=3).to(device)
    assert joint.total.device.type == device and seg.tp.device.type == device
    pred, gt = _batches(5)[0]
    joint.update(pred.to(device), gt.to(device))
    labels = torch.tensor([[[0, 1], [2, 1]]], device=device)
    seg.update(labels, labels.clamp(max=1))
    assert joint.compute().device.type == device and seg.compute().device.type == device
    torch.testing.assert_close(joint.compute().cpu(), pa_mpjpe(pred, gt))
    # float32 or half does not lower the precision of the state
    joint.half()
    assert joint.total.dtype == torch.float64


def test_inputs_on_another_device_than_the_metric_are_refused():
    metric = MPJPE().to("meta")
    pred, gt = _batches(6)[0]
    with pytest.raises(ValueError, match=r"^pred: expected a tensor on meta \(the device of "
                                         r"the metric's state \(move the metric with "):
        metric.update(pred, gt)


def _segmentation_batches(seed):
    g = torch.Generator().manual_seed(seed)
    preds = [torch.randint(0, 7, (k + 1, 5, 6), generator=g) for k in range(3)]
    targets = [torch.randint(0, 7, (k + 1, 5, 6), generator=g) for k in range(3)]
    targets[1][0, :2] = 255  # some ignored pixels
    return preds, targets


@pytest.mark.parametrize("foreground", [False, True])
@pytest.mark.parametrize("ignored", ["excluded", "as_background", "as_correct"])
def test_segmentation_scalar_metrics_equal_the_functional_scores(foreground, ignored):
    preds, targets = _segmentation_batches(7)
    options = dict(ignore_index=255, ignored_as_background=ignored == "as_background",
                   count_ignored_as_correct=ignored == "as_correct")
    metrics = [cls(foreground=foreground, **options)
               for cls in (SegmentationMetric, SegmentationAccuracy, SegmentationF1)]
    for metric in metrics:
        assert metric._reductions["tp"].__name__ == "dim_zero_sum"
        assert metric.state_dict() == {}
        for p, t in zip(preds, targets):
            metric.update(p, t)
    flat_p = torch.cat([p.flatten(0, 1) for p in preds])[None]
    flat_t = torch.cat([t.flatten(0, 1) for t in targets])[None]
    score = foreground_scores if foreground else segmentation_scores
    whole = score(flat_p, flat_t, **options)
    scores, accuracy, f1 = (m.compute() for m in metrics)
    torch.testing.assert_close(scores.per_class_f1, whole.per_class_f1, equal_nan=True)
    torch.testing.assert_close(accuracy, whole.accuracy)
    torch.testing.assert_close(f1, whole.f1)


def test_segmentation_f1_against_plain_python_counts():
    # an independent count: plain Python over the pixels
    preds, targets = _segmentation_batches(8)
    metric = SegmentationF1(ignore_index=255)
    tp, fp, fn = [0] * 7, [0] * 7, [0] * 7
    for p, t in zip(preds, targets):
        metric.update(p, t)
        for a, b in zip(p.flatten().tolist(), t.flatten().tolist()):
            if b == 255:
                continue
            if a == b:
                tp[a] += 1
            else:
                fp[a] += 1
                fn[b] += 1
    f1 = [2 * tp[c] / (2 * tp[c] + fp[c] + fn[c]) for c in range(7) if tp[c] + fp[c] + fn[c]]
    assert abs(float(metric.compute()) - sum(f1) / len(f1)) < 1e-12


def test_every_pixel_ignored():
    pred, target = torch.zeros(1, 3, 3, dtype=torch.int64), torch.full((1, 3, 3), 255)
    for cls in (SegmentationMetric, SegmentationAccuracy, SegmentationF1):
        metric = cls(ignore_index=255)
        metric.update(pred, target)
        with pytest.raises(ValueError, match=rf"^{cls.__name__}.compute: expected at least one "
                                             "counted pixel"):
            metric.compute()
    # counted as correct: accuracy 1 (the convention), F1 undefined: NaN with a warning
    metric = SegmentationMetric(ignore_index=255, count_ignored_as_correct=True)
    metric.update(pred, target)
    with pytest.warns(UserWarning, match="every target pixel is ignore_index.*F1 is undefined"):
        scores = metric.compute()
    assert float(scores.accuracy) == 1.0 and math.isnan(float(scores.f1))
    assert bool(scores.per_class_f1.isnan().all())
    f1 = SegmentationF1(ignore_index=255, count_ignored_as_correct=True)
    f1.update(pred, target)
    with pytest.warns(UserWarning, match="F1 is undefined"):
        assert math.isnan(float(f1.compute()))
    # one counted pixel is enough: no warning
    target[0, 0, 0] = 0
    f1.reset()
    f1.update(pred, target)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert float(f1.compute()) == 1.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rank_worker(rank: int, world: int, port: int, queue) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    dist.init_process_group("gloo", rank=rank, world_size=world)
    try:
        joint = PAMPJPE()
        seg = SegmentationF1(ignore_index=255)
        preds, targets = _segmentation_batches(9)
        for k, (pred, gt) in enumerate(_batches(10, sizes=(2, 3, 1, 4))):
            if k % world == rank:  # each rank sees its own batches
                joint.update(pred, gt)
        for k, (p, t) in enumerate(zip(preds, targets)):
            if k % world == rank:
                seg.update(p, t)
        local = int(joint.count)
        queue.put((rank, local, float(joint.compute()), float(seg.compute()),
                   int(joint.count)))
    finally:
        dist.destroy_process_group()


def test_compute_syncs_across_processes():
    """Two gloo processes: each rank's compute is the metric of both ranks' batches."""
    context = mp.get_context("spawn")
    queue = context.SimpleQueue()
    mp.start_processes(_rank_worker, args=(2, _free_port(), queue), nprocs=2,
                       start_method="spawn")
    results = sorted(queue.get() for _ in range(2))
    batches = _batches(10, sizes=(2, 3, 1, 4))
    expected = float(pa_mpjpe(torch.cat([p for p, _ in batches]),
                              torch.cat([g for _, g in batches])))
    preds, targets = _segmentation_batches(9)
    expected_f1 = float(segmentation_scores(
        torch.cat([p.flatten(0, 1) for p in preds])[None],
        torch.cat([t.flatten(0, 1) for t in targets])[None], ignore_index=255).f1)
    assert [r[1] for r in results] == [2 + 1, 3 + 4]  # rank 0: batches 0, 2; rank 1: 1, 3
    for _, local, error, f1, count_after in results:
        assert abs(error - expected) < 1e-9 and abs(f1 - expected_f1) < 1e-12
        assert count_after == local  # compute unsyncs: each rank keeps its own state


def test_lightning_logs_the_metric_objects(tmp_path):
    pl = pytest.importorskip("pytorch_lightning")
    batches = _batches(11, sizes=(2, 3, 4))
    g = torch.Generator().manual_seed(12)
    labels = [(torch.randint(0, 7, (n, 4, 4), generator=g),
               torch.randint(0, 7, (n, 4, 4), generator=g)) for n in (2, 3, 4)]

    class Tiny(pl.LightningModule):
        def __init__(self):
            super().__init__()
            self.scale = torch.nn.Parameter(torch.ones(()))
            self.val_mpjpe = MPJPE(root=0)
            self.val_pa_mpjpe = PAMPJPE()
            self.val_f1 = SegmentationF1()

        def validation_step(self, batch, batch_idx):
            pred, gt, seg_pred, seg_target = batch
            size = pred.shape[0]
            self.val_mpjpe.update(self.scale * pred, gt)
            self.val_pa_mpjpe.update(self.scale * pred, gt)
            self.val_f1.update(seg_pred, seg_target)
            self.log("val/mpjpe", self.val_mpjpe, batch_size=size)
            self.log("val/pa_mpjpe", self.val_pa_mpjpe, batch_size=size)
            self.log("val/f1", self.val_f1, batch_size=size)

    data = torch.utils.data.DataLoader(  # batch_size=None: the batches as they are
        [(p, t, a, b) for (p, t), (a, b) in zip(batches, labels)], batch_size=None)
    trainer = pl.Trainer(accelerator="cpu", devices=1, logger=False,
                         enable_checkpointing=False, enable_progress_bar=False,
                         enable_model_summary=False, default_root_dir=tmp_path)
    logged = trainer.validate(Tiny(), dataloaders=data, verbose=False)[0]
    pred = torch.cat([p for p, _ in batches])
    gt = torch.cat([t for _, t in batches])
    assert abs(logged["val/mpjpe"] - float(mpjpe(pred, gt, root=0))) < 1e-4
    assert abs(logged["val/pa_mpjpe"] - float(pa_mpjpe(pred, gt))) < 1e-4
    whole = segmentation_scores(torch.cat([a.flatten(0, 1) for a, _ in labels])[None],
                                torch.cat([b.flatten(0, 1) for _, b in labels])[None])
    assert abs(logged["val/f1"] - float(whole.f1)) < 1e-6


@pytest.mark.parametrize("build", [lambda: MPJPE(), lambda: SegmentationMetric(num_classes=3)])
def test_set_dtype_keeps_the_exact_state(build):
    # torchmetrics' set_dtype(float16) would make the count float16 (exact only up to
    # 2048) and the millimetre sum overflow at 65504: 12000 samples then gave inf
    metric = build()
    before = {name: getattr(metric, name).dtype for name in metric._defaults}
    assert metric.set_dtype(torch.float16) is metric
    assert {name: getattr(metric, name).dtype for name in metric._defaults} == before


def test_mpjpe_of_many_samples_after_set_dtype_is_the_float64_mean():
    g = torch.Generator().manual_seed(3)
    pred = torch.rand(12_000, 4, 3, generator=g, dtype=torch.float64)
    gt = torch.rand(12_000, 4, 3, generator=g, dtype=torch.float64)
    metric = MPJPE().set_dtype(torch.float16)
    for start in range(0, 12_000, 3000):
        metric.update(pred[start:start + 3000].half(), gt[start:start + 3000].half())
    expected = 1000 * (pred.half().double() - gt.half().double()).norm(dim=-1).mean()
    torch.testing.assert_close(metric.compute().double(), expected, rtol=1e-3, atol=0)


def test_a_persistent_state_loads_only_into_a_metric_of_the_same_settings():
    """``persistent(True)`` puts the state in ``state_dict``: the sums of a
    ``PAMPJPE(joints=[0, 1])`` loaded into a ``PAMPJPE()`` were taken as its own, and its
    ``compute`` returned the two-joint error as the all-joint one."""
    from kornia_tpose.metrics.segmentation import SegmentationAccuracy

    g = torch.Generator().manual_seed(0)
    pred, gt = torch.randn(4, 5, 3, generator=g), torch.randn(4, 5, 3, generator=g)
    subset = PAMPJPE(joints=[0, 1])
    subset.persistent(True)
    subset.update(pred, gt)
    saved = subset.state_dict()
    every = PAMPJPE()
    every.persistent(True)
    with pytest.raises(RuntimeError, match=r"update_key: expected the state of a metric with "
                       r"this one's settings \(PAMPJPE\(root=None, joints=None\)\), got "
                       r"the state of a metric with other settings"):
        every.load_state_dict(saved)
    assert int(every.count) == 0  # nothing of it was loaded
    with pytest.raises(RuntimeError, match="update_key"):
        MPJPE(joints=[0, 1]).load_state_dict(saved)  # another metric of the same joints
    same = PAMPJPE(joints=[0, 1])
    same.persistent(True)
    same.load_state_dict(saved)  # the same settings: the same result
    assert same.compute() == subset.compute()
    # the segmentation metrics: another ignored label is another state
    labels = torch.randint(0, 3, (2, 4, 4), generator=g)
    seen = SegmentationAccuracy(num_classes=3, ignore_index=2)
    seen.persistent(True)
    seen.update(labels, labels.flip(-1))
    other = SegmentationAccuracy(num_classes=3)
    other.persistent(True)
    with pytest.raises(RuntimeError, match="update_key"):
        other.load_state_dict(seen.state_dict())
