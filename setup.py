"""Build of the optional native kernels (all metadata is in pyproject.toml).

``kornia_tpose.kernels._skinning`` (sparse skinning: AVX-512F and AVX2 + FMA variants, one
chosen at run time by the x86-64 CPU), ``kornia_tpose.kernels._blend`` (the blend-shape
product with a packed matrix, AVX2 + FMA), ``kornia_tpose.kernels._occlusion`` (per-texel
occlusion) and ``kornia_tpose.kernels._pairs`` (the texture loss's pair sums), both
portable C, are small C extensions without dependencies (no torch headers).
The skinning and blend kernels are built on x86-64, the portable two everywhere but
Windows. They are optional: where they cannot be compiled (no C compiler, another
architecture or compiler), the package installs without them and uses its PyTorch code paths.
"""

import platform
import sys

from setuptools import Extension, setup


def kernel(name: str, *flags: str) -> Extension:
    """The optional C extension ``kornia_tpose.kernels.<name>`` (built where it compiles)."""
    return Extension(
        f"kornia_tpose.kernels.{name}",
        sources=[f"kornia_tpose/kernels/{name}.c"],
        depends=["kornia_tpose/kernels/_team.h", "kornia_tpose/kernels/_cpu.h"],
        extra_compile_args=["-O3", "-std=c99", *flags],
        optional=True,
    )


ext_modules = []
if sys.platform != "win32":
    # Portable C (GCC or Clang). The occlusion kernel without contraction into FMAs, so
    # that it computes what its reference does.
    ext_modules += [kernel("_pairs"), kernel("_occlusion", "-ffp-contract=off")]
    if platform.machine().lower() in ("x86_64", "amd64"):
        ext_modules.append(kernel("_skinning"))  # AVX-512F and AVX2 + FMA intrinsics
        ext_modules.append(kernel("_blend"))  # AVX2 + FMA intrinsics

setup(ext_modules=ext_modules)
