"""The Anny body: a free, realistic human body model behind SMPL's interface.

Anny (NAVER LABS; code Apache-2.0, MakeHuman assets CC0; PyPI ``anny``) is converted
once into a compact file (:func:`convert_anny`); :func:`anny_body` builds the
:class:`AnnyBody` layer from it, converting on first use.
"""

from kornia_tpose.body.anny.convert import (
    PHENOTYPE_LABELS,
    betas_to_phenotypes,
    cache_dir,
    convert_anny,
    converted_path,
    find_converted,
    phenotypes_to_betas,
)
from kornia_tpose.body.anny.lbs import anny_lbs, tpose_rotations
from kornia_tpose.body.anny.model import AnnyBody, anny_body
from kornia_tpose.body.anny.tree import ANNY_JOINT_NAMES, ANNY_PARENTS, JOINT_BONES, bone_to_joint

__all__ = [
    "ANNY_JOINT_NAMES",
    "ANNY_PARENTS",
    "JOINT_BONES",
    "PHENOTYPE_LABELS",
    "AnnyBody",
    "anny_body",
    "anny_lbs",
    "betas_to_phenotypes",
    "bone_to_joint",
    "cache_dir",
    "convert_anny",
    "converted_path",
    "find_converted",
    "phenotypes_to_betas",
    "tpose_rotations",
]
