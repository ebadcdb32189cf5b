"""Reference checks of the body layer: the SMPL layer against the ``smplx`` package."""

from __future__ import annotations

import numpy as np
import torch

from kornia_tpose.body.smpl import SMPL
from kornia_tpose.body.synthetic import synthetic_smpl_arrays
from kornia_tpose.kernels import native_path
from kornia_tpose.reference.registry import CheckResult, reference_check

__all__ = ["check_smpl_vs_smplx"]

_TOL = {torch.float32: 1e-5, torch.float64: 1e-9}


@reference_check("smpl_vs_smplx", cases=8, requires=("smplx", "scipy"))
def check_smpl_vs_smplx(seed: int, cases: int) -> CheckResult:
    """SMPL vertices and joints against ``smplx.SMPL`` on the same (synthetic) model arrays.

    Each case draws a body (one of the three synthetic genders), a batch of random
    poses (axis-angle with up to ~2 rad per joint), betas, a translation and an input
    form (axis-angle, rotation matrices, 6D interleaved, 6D columns); smplx gets the
    same pose as rotation matrices computed by scipy (``Rotation.from_rotvec``). The
    figure is the worst absolute vertex or joint error (metres) over all cases, held to
    1e-9 in float64 and 1e-5 in float32 (both dtypes run in every case). float32 goes
    through the native skinning kernel where it is built
    (:func:`kornia_tpose.kernels.native_path`; the detail says which).
    """
    import smplx
    from scipy.spatial.transform import Rotation
    from smplx.utils import Struct

    rng = np.random.default_rng(seed)
    forms = ("axis_angle", "rotmat", "rot6d_interleaved", "rot6d_columns")
    worst = {torch.float32: 0.0, torch.float64: 0.0}
    worst_case = ""
    extra = {"vertex_ids": dict.fromkeys(["nose", "reye", "leye", "rear", "lear"], 0),
             "use_hands": False, "use_feet_keypoints": False}
    for case in range(cases):
        gender = ("neutral", "male", "female")[case % 3]
        arrays = synthetic_smpl_arrays(gender)
        data = dict(arrays, J_regressor=arrays["J_regressor"].toarray())
        batch = int(rng.integers(1, 9))
        axis_angle = rng.normal(size=(batch, 24, 3)) * rng.uniform(0.1, 1.2)
        rotmats = Rotation.from_rotvec(axis_angle.reshape(-1, 3)).as_matrix()
        rotmats = rotmats.reshape(batch, 24, 3, 3)
        num_betas = int(rng.integers(1, 11))
        betas = rng.normal(size=(batch, num_betas)) * 2.0
        transl = rng.normal(size=(batch, 3))
        form = forms[case % len(forms)]
        for dtype in (torch.float32, torch.float64):
            t = lambda x, dtype=dtype: torch.as_tensor(x, dtype=dtype)  # noqa: E731
            ours = SMPL.from_arrays(data, dtype=dtype)
            ref = smplx.SMPL(model_path="", data_struct=Struct(**data), dtype=dtype, **extra)
            r = t(rotmats)
            if form == "axis_angle":
                pose, kw = t(axis_angle), {}
            elif form == "rotmat":
                pose, kw = r, {"pose_type": "rotmat"}
            elif form == "rot6d_interleaved":
                pose = r[..., :, :2].reshape(batch, 24, 6)
                kw = {"pose_type": "rot6d", "rot6d_layout": "interleaved"}
            else:
                pose = torch.cat([r[..., :, 0], r[..., :, 1]], dim=-1)
                kw = {"pose_type": "rot6d", "rot6d_layout": "columns"}
            out = ours(pose=pose, betas=t(betas), transl=t(transl), **kw)
            padded = np.zeros((batch, 10))
            padded[:, :num_betas] = betas
            exp = ref(global_orient=r[:, :1], body_pose=r[:, 1:], betas=t(padded),
                      transl=t(transl), pose2rot=False)
            err = max((out.vertices - exp.vertices).abs().max().item(),
                      (out.joints - exp.joints[:, :24]).abs().max().item())
            if err / _TOL[dtype] > worst[dtype] / _TOL[dtype]:
                worst[dtype] = err
                if dtype == torch.float64:
                    worst_case = f"case {case} ({gender}, {form}, batch {batch})"
    passed = all(worst[d] <= _TOL[d] for d in worst)
    return CheckResult(
        name="smpl_vs_smplx",
        cases=cases,
        agreement=worst[torch.float64],
        tolerance="<= 1e-9 (float64), <= 1e-5 (float32)",
        passed=passed,
        metric="max abs vertex/joint error, metres (float64)",
        detail=(f"float32 worst {worst[torch.float32]:.3g} (skinning: {native_path()}); "
                f"float64 worst at {worst_case}"),
    )
