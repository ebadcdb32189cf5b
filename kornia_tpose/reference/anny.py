"""Reference checks of the Anny body against the ``anny`` package's own forward pass.

* ``anny_vs_anny_forward``: random poses of the 24 driven joints (and the T-pose) at
  the mean phenotype. Each pose of :class:`~kornia_tpose.body.anny.AnnyBody` is turned
  into Anny's own pose parameters: every Anny bone is given the world pose that its
  joint's skinning transform gives it, and Anny's ``get_pose_parameterization``
  expresses those poses as its local ``"local-ref"`` deltas. Anny's forward pass (its
  kinematic chain and its own skinning of its own rest mesh, float64) must then
  reproduce our vertices; and the deltas must be pure rotations about Anny's bone
  heads for every bone except the root and the first bones of the fingers and toes
  that follow the hand and foot joints, i.e. our skeleton is Anny's.
* ``anny_shape_linearisation``: the rest (A-pose) vertices of the linear shape space
  against Anny's rest vertices at random phenotypes within ``0.25`` of the mean
  (``|beta| <= 0.5``), the age no younger than the mean's (``0 <= beta_age <= 0.5``:
  the linear space does not model growth); the figure is the worst vertex error in
  millimetres, and the mean over the cases' vertices is bounded too, from
  ``LINEARISATION_MEAN_MIN_CASES`` (16) cases on (a bound of the distribution).
"""

from __future__ import annotations

import numpy as np
import torch

from kornia_tpose.reference.registry import CheckResult, reference_check

__all__ = ["check_anny_vs_anny_forward", "check_anny_shape_linearisation"]

#: Worst vertex distance allowed between our forward pass and Anny's (metres, float64).
FORWARD_TOLERANCE = 1e-9
#: Worst and mean rest-vertex error of the linear shape space at |beta| <= 0.5 (mm).
LINEARISATION_TOLERANCE_MM = 30.0
LINEARISATION_MEAN_TOLERANCE_MM = 5.0
#: The mean bound is one of the phenotype distribution (docs: the body models page,
#: 3.9 mm), judged on at least this many phenotypes (the check's default): one drawn
#: phenotype may exceed it (5.95 mm with ``--cases 1``) without contradicting it.
LINEARISATION_MEAN_MIN_CASES = 16


def _models(dtype: torch.dtype = torch.float64):  # noqa: ANN202 - (anny model, AnnyBody)
    import anny

    from kornia_tpose.body.anny import anny_body

    return anny.Anny(), anny_body(dtype=dtype)


def _mean_phenotypes() -> torch.Tensor:
    from kornia_tpose.body.anny.convert import MEAN_PHENOTYPES

    return torch.tensor([MEAN_PHENOTYPES], dtype=torch.float64)


def _rigid(rotation: torch.Tensor, translation: torch.Tensor) -> torch.Tensor:
    out = torch.zeros(*rotation.shape[:-2], 4, 4, dtype=rotation.dtype)
    out[..., :3, :3] = rotation
    out[..., :3, 3] = translation
    out[..., 3, 3] = 1.0
    return out


def anny_pose_parameters(model, body, rotmats: torch.Tensor):  # noqa: ANN001, ANN201
    """Anny's ``"local-ref"`` deltas ``(B, 104, 4, 4)`` reproducing our pose ``rotmats``.

    Args:
        model: the ``anny.Anny()`` model (float64, default rig).
        body: the float64 :class:`~kornia_tpose.body.anny.AnnyBody`.
        rotmats: ``(B, 24, 3, 3)`` our pose at the mean shape.
    """
    from kornia_tpose.body.anny.convert import BLENDER_TO_BODY
    from kornia_tpose.body.anny.lbs import canonical_transforms
    from kornia_tpose.body.anny.tree import bone_to_joint

    b = rotmats.shape[0]
    rest_joints = body.joint_template.expand(b, -1, -1)
    transforms, _ = canonical_transforms(rotmats, rest_joints)
    root_r, root_j = rotmats[:, 0], rest_joints[:, 0]
    shift = root_j - (root_r @ root_j.unsqueeze(-1)).squeeze(-1)
    rotation = root_r[:, None] @ transforms[..., :3]
    translation = (root_r[:, None] @ transforms[..., 3:]).squeeze(-1) + shift[:, None]
    c = torch.as_tensor(BLENDER_TO_BODY)
    ours = _rigid(c.T @ rotation @ c, translation @ c)  # in Anny's frame
    joint_of_bone = bone_to_joint(model.bone_labels, model.bone_parents)
    with torch.no_grad():
        rest = model(phenotype_kwargs=_mean_phenotypes())
    rest_poses = rest["rest_bone_poses"].expand(b, -1, -1, -1)
    world = ours[:, joint_of_bone] @ rest_poses
    return model.get_pose_parameterization(
        {"rest_bone_poses": rest_poses, "bone_poses": world}, "local-ref"
    )


def _free_translation_bones(labels: list[str]) -> list[int]:
    """The bones whose deltas may translate (the root, off-centre finger and toe bases).

    The first bones of the fingers and toes other than the middle ones turn about the
    hand / foot joint, not about their own head.
    """
    first = ("finger1-1", "finger2-1", "finger4-1", "finger5-1",
             "toe1-1", "toe2-1", "toe4-1", "toe5-1")  # fmt: skip
    return [0] + [i for i, label in enumerate(labels) if label.split(".")[0] in first]


@reference_check("anny_vs_anny_forward", cases=6, requires=("anny",))
def check_anny_vs_anny_forward(seed: int, cases: int) -> CheckResult:
    """Our forward pass against Anny's at the T-pose and random driven-joint poses."""
    from kornia_tpose.body.anny.convert import BLENDER_TO_BODY
    from kornia_tpose.geometry.rotations import axis_angle_to_rotmat

    model, body = _models()
    g = torch.Generator().manual_seed(seed)
    pose = 0.5 * torch.randn(cases, 24, 3, generator=g, dtype=torch.float64)
    pose[0] = 0.0
    rotmats = axis_angle_to_rotmat(pose)
    with torch.no_grad():
        ours = body(pose=rotmats, pose_type="rotmat").vertices
        deltas = anny_pose_parameters(model, body, rotmats)
        theirs = model(pose_parameters=deltas, phenotype_kwargs=_mean_phenotypes())
    theirs = theirs["vertices"]
    theirs = theirs @ torch.as_tensor(BLENDER_TO_BODY).T
    errors = (ours - theirs).norm(dim=-1).amax(dim=-1)
    mask = torch.ones(deltas.shape[1], dtype=torch.bool)
    mask[_free_translation_bones(list(model.bone_labels))] = False
    slip = deltas[:, mask, :3, 3].norm(dim=-1).amax().item()
    worst = max(errors.max().item(), slip)
    return CheckResult(
        name="anny_vs_anny_forward",
        cases=cases,
        agreement=worst,
        tolerance=f"<= {FORWARD_TOLERANCE:g} m",
        passed=bool(worst <= FORWARD_TOLERANCE),
        metric="worst vertex distance / bone-head slip (m, float64)",
        detail=f"seed={seed}; worst vertex {errors.max().item():.3g} m (case "
        f"{int(errors.argmax())}), worst bone-head slip {slip:.3g} m",
    )


@reference_check("anny_shape_linearisation", cases=16, requires=("anny",))
def check_anny_shape_linearisation(seed: int, cases: int) -> CheckResult:
    """The linear shape space against Anny's rest vertices at ``|beta| <= 0.5``."""
    from kornia_tpose.body.anny.convert import (
        BLENDER_TO_BODY,
        PHENOTYPE_LABELS,
        phenotypes_to_betas,
    )
    from kornia_tpose.body.lbs import blend_shapes

    model, body = _models()
    g = torch.Generator().manual_seed(seed)
    u = 2.0 * torch.rand(cases, 6, generator=g, dtype=torch.float64) - 1.0
    u[:, PHENOTYPE_LABELS.index("age")] = u[:, PHENOTYPE_LABELS.index("age")].abs()
    phenotypes = _mean_phenotypes() + 0.25 * u
    with torch.no_grad():
        theirs = model(phenotype_kwargs=phenotypes)["rest_vertices"]
        betas = phenotypes_to_betas(phenotypes)
        ours = blend_shapes(betas, body.shapedirs, body.v_template.t()).transpose(1, 2)
    theirs = theirs @ torch.as_tensor(BLENDER_TO_BODY).T
    errors = (ours - theirs).norm(dim=-1)
    worst = 1000.0 * errors.amax().item()
    mean = 1000.0 * errors.mean().item()
    case = int(errors.amax(dim=-1).argmax())
    judged = cases >= LINEARISATION_MEAN_MIN_CASES
    mean_ok = mean <= LINEARISATION_MEAN_TOLERANCE_MM or not judged
    return CheckResult(
        name="anny_shape_linearisation",
        cases=cases,
        agreement=worst,
        tolerance=f"<= {LINEARISATION_TOLERANCE_MM:g} mm (mean <= "
        f"{LINEARISATION_MEAN_TOLERANCE_MM:g} mm over >= {LINEARISATION_MEAN_MIN_CASES} "
        "cases)",
        passed=bool(worst <= LINEARISATION_TOLERANCE_MM and mean_ok),
        metric="worst rest-vertex error (mm), |beta| <= 0.5",
        detail=f"seed={seed}; mean {mean:.2f} mm"
        + ("" if judged else f" (not judged: fewer than {LINEARISATION_MEAN_MIN_CASES} "
           "cases)")
        + f"; worst case phenotypes {np.round(phenotypes[case].numpy(), 3).tolist()}",
    )
