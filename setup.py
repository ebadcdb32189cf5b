"""Build of the optional native skinning kernel (all metadata is in pyproject.toml).

``kornia_tpose.kernels._skinning`` is a small C extension without dependencies (no torch
headers): AVX-512F and AVX2 + FMA variants, one chosen at run time by the x86-64 CPU. It is
optional: where it cannot be compiled (no C compiler, another architecture or
compiler), the package installs without it and uses its PyTorch code path.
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
            extra_compile_args=["-O3", "-std=c99"],
            optional=True,
        )
    )

setup(ext_modules=ext_modules)
