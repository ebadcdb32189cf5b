"""Build of the optional native skinning kernel (all metadata is in pyproject.toml).

``kornia_tpose.kernels._skinning`` (sparse skinning: AVX-512F and AVX2 + FMA variants, one
chosen at run time by the x86-64 CPU), ``kornia_tpose.kernels._occlusion`` (per-texel
occlusion) and ``kornia_tpose.kernels._pairs`` (the texture loss's pair sums), both
portable C, are small C extensions without dependencies (no torch headers).
They are optional: where they cannot be compiled (no C compiler, another architecture or
compiler), the package installs without them and uses its PyTorch code paths.
"""

import platform
import sys

from setuptools import Extension, setup

ext_modules = []
if platform.machine().lower() in ("x86_64", "amd64") and sys.platform != "win32":
    ext_modules.append(
        Extension(
            "kornia_tpose.kernels._skinning",
            sources=["kornia_tpose/kernels/_skinning.c"],
            depends=["kornia_tpose/kernels/_team.h"],
            extra_compile_args=["-O3", "-std=c99"],
            optional=True,
        )
    )
    ext_modules.append(
        Extension(
            "kornia_tpose.kernels._pairs",
            sources=["kornia_tpose/kernels/_pairs.c"],
            depends=["kornia_tpose/kernels/_team.h"],
            extra_compile_args=["-O3", "-std=c99"],
            optional=True,
        )
    )
    # Portable C; no contraction into FMAs, so that it computes what its reference does.
    ext_modules.append(
        Extension(
            "kornia_tpose.kernels._occlusion",
            sources=["kornia_tpose/kernels/_occlusion.c"],
            depends=["kornia_tpose/kernels/_team.h"],
            extra_compile_args=["-O3", "-std=c99", "-ffp-contract=off"],
            optional=True,
        )
    )

setup(ext_modules=ext_modules)
