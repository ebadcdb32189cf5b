"""Benchmark: issue #16's GPU rows, each against its peer on the same device, in one run.

1. **SMPL vs smplx**, batch 64, forward (no grad) and forward + backward (pose and betas
   require grad; ``(vertices * g).sum() + joints.sum()`` back-propagated), on random
   arrays of SMPL's sizes (:func:`benchmarks.bench_smpl.smpl_size_arrays`, no
   denormals). Target: ratio <= 0.35 forward, <= 0.5 forward + backward.
2. **The supervision against the network it supervises**: texture maps
   (:class:`~kornia_tpose.texture.TextureMapper`, R = 128, 224 x 224 images) and the
   texture consistency loss of batch 64 (clips of 5), forward + backward to the
   vertices and cameras, against the forward + backward of a ResNet-50 regressor
   (:func:`~kornia_tpose.models.resnet50_backbone` with HMR's iterative head) at batch
   64 on the same images. Target: ratio < 1 (the supervision costs less than the
   network). The ResNet-50 row needs torchvision; without it the row says so.

Timing: the two sides of a row alternate, each call synchronised on the device
(:func:`benchmarks.common.timed`); median over ``--repeats`` after two warm-up calls.
Prints the device and the ratios; writes ``--out`` (JSON). ``--quick`` shrinks every
size (a smoke test that runs on the CPU; its numbers measure nothing).

Run: ``python -m benchmarks.bench_gpu [--device cuda] [--repeats 10] [--out FILE]``
(part of ``benchmarks/gpu_checks.sh``).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import statistics
from pathlib import Path

import torch

from benchmarks.bench_loss_step import make_inputs
from benchmarks.bench_smpl import N_BETAS, N_JOINTS, build, smpl_size_arrays
from benchmarks.common import no_denormals, timed
from kornia_tpose.body.synthetic import synthetic_smpl, synthetic_uv
from kornia_tpose.geometry.camera import WeakPerspectiveCamera
from kornia_tpose.losses.texture_consistency import texture_consistency_loss
from kornia_tpose.models import PoseRegressor, resnet50_backbone
from kornia_tpose.texture import TextureMapper
from kornia_tpose.texture.atlas import UVAtlas


def paired(ours, peer, device: torch.device, repeats: int) -> dict[str, float]:
    """Median seconds of ``ours()`` and ``peer()`` (alternating) and their ratio."""
    for _ in range(2):
        ours(), peer()
    times = {"ours": [], "peer": []}
    for i in range(repeats):
        order = (("ours", ours), ("peer", peer)) if i % 2 == 0 else (("peer", peer),
                                                                     ("ours", ours))
        for name, fn in order:
            times[name].append(timed(fn, device=device))
    out = {name: statistics.median(values) for name, values in times.items()}
    out["ratio"] = out["ours"] / out["peer"]
    return out


def smpl_models(device: torch.device) -> dict[str, torch.nn.Module]:
    """Ours and smplx's SMPL on the same random arrays of SMPL's sizes."""
    arrays = smpl_size_arrays()
    return {impl: build(impl, arrays).to(device) for impl in ("ours", "smplx")}


def smpl_calls(models: dict[str, torch.nn.Module], batch: int, device: torch.device,
               backward: bool):
    gen = torch.Generator().manual_seed(0)
    pose = (torch.randn(batch, N_JOINTS, 3, generator=gen) * 0.5).to(device)
    betas = torch.randn(batch, N_BETAS, generator=gen).to(device)
    transl = torch.randn(batch, 3, generator=gen).to(device)
    vertices = models["ours"].v_template.shape[0]
    g = no_denormals(torch.randn(batch, vertices, 3, generator=gen)).to(device)

    def call(impl: str):
        def run() -> None:
            p = pose.detach().requires_grad_(backward)
            b = betas.detach().requires_grad_(backward)
            with torch.set_grad_enabled(backward):
                if impl == "ours":
                    out = models[impl](pose=p, betas=b, transl=transl)
                else:
                    out = models[impl](global_orient=p[:, 0], body_pose=p[:, 1:].flatten(1),
                                       betas=b, transl=transl)
                if backward:
                    ((out.vertices * g).sum() + out.joints.sum()).backward()
        return run

    return call("ours"), call("smplx")


def supervision_calls(batch: int, size: int, resolution: int, device: torch.device):
    smpl = synthetic_smpl(device=device)
    uv, uv_faces = synthetic_uv()
    atlas = UVAtlas.from_arrays(uv, uv_faces, resolution, faces=smpl.faces.cpu())
    mapper = TextureMapper(smpl.faces.cpu(), atlas).to(device)
    pose, betas, cam, images, _, _, group = make_inputs(batch, 5, size, device, seed=0)
    with torch.no_grad():
        vertices = smpl(pose=pose, betas=betas).vertices

    def supervision() -> None:
        v, c = vertices.detach().requires_grad_(), cam.detach().requires_grad_()
        maps = mapper(images, v, WeakPerspectiveCamera.from_vector(c))
        texture_consistency_loss(maps.texture, maps.visibility, group).backward()

    network = None
    if importlib.util.find_spec("torchvision") is not None:
        net = PoseRegressor(resnet50_backbone()).to(device)

        def network() -> None:
            out = net(images)
            (out.rot6d.sum() + out.betas.sum() + out.camera.sum()).backward()
            net.zero_grad(set_to_none=True)

    return supervision, network


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--out", default="benchmarks/results/bench_gpu.json")
    parser.add_argument("--quick", action="store_true", help="tiny sizes (a smoke test)")
    args = parser.parse_args(argv)
    device = torch.device(args.device)
    batch, size, resolution = (4, 32, 16) if args.quick else (64, 224, 128)
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "CPU"
    print(f"device: {name}; batch {batch}, {size}^2 images, R = {resolution}")
    report = {"device": name, "batch": batch, "size": size, "resolution": resolution}
    models = smpl_models(device)
    for mode, backward, target in (("forward", False, 0.35),
                                   ("forward_backward", True, 0.5)):
        row = paired(*smpl_calls(models, batch, device, backward), device, args.repeats)
        report[f"smpl_{mode}"] = row
        print(f"SMPL {mode:<17} ours {1e3 * row['ours']:8.3f} ms  smplx "
              f"{1e3 * row['peer']:8.3f} ms  ratio {row['ratio']:.3f} (target <= {target})")
    supervision, network = supervision_calls(batch, size, resolution, device)
    if network is None:
        seconds = statistics.median(timed(supervision, device=device)
                                    for _ in range(args.repeats))
        report["supervision"] = {"ours": seconds}
        print(f"texture maps + loss {1e3 * seconds:8.3f} ms; the ResNet-50 regressor: not "
              "measured (torchvision is not installed)")
    else:
        row = paired(supervision, network, device, args.repeats)
        report["supervision_vs_resnet50"] = row
        print(f"texture maps + loss {1e3 * row['ours']:8.3f} ms  ResNet-50 regressor "
              f"{1e3 * row['peer']:8.3f} ms  ratio {row['ratio']:.3f} (target < 1)")
    if args.quick:
        print("warning: --quick is a smoke test: these numbers measure nothing")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
