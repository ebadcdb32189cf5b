"""File fuzzing: truncated and byte-flipped OBJ, npz and pkl model files (issue 14).

Every damaged file is loaded in a fresh interpreter (``sys.executable -c ...``), so
that a crash (a segfault in a native library) fails the test instead of killing the
run. Each load must end with exit code 0, printing ``OK`` (the damage left a valid
file) or the name of the loader's own error class and its message: never a crash,
never another exception.

The per-file loads import only the loader module (``kornia_tpose/body/io.py`` or
``kornia_tpose/texture/obj.py``, which need numpy and scipy, not torch) to keep the
many interpreters cheap; one more interpreter per format runs the public entry
points (``SMPL.from_file``, ``TextureMapper.from_obj``) on every damaged file.
"""

from __future__ import annotations

import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import kornia_tpose
from kornia_tpose.body.synthetic import synthetic_smpl_arrays, write_synthetic_model

PACKAGE = Path(kornia_tpose.__file__).parent
LOADER = {
    "obj": (PACKAGE / "texture" / "obj.py", "load_uv_obj", {"OBJFileError"}),
    "npz": (PACKAGE / "body" / "io.py", "load_smpl_arrays", {"SMPLFileError"}),
    "pkl": (PACKAGE / "body" / "io.py", "load_smpl_arrays",
            {"SMPLFileError", "UnsafePickleError"}),
    "pkl5": (PACKAGE / "body" / "io.py", "load_smpl_arrays",
             {"SMPLFileError", "UnsafePickleError"}),
}
TRUNCATIONS = [0.0, 0.01, 0.25, 0.5, 0.75, 0.99]
FLIPS = 10  # byte flips per format, at seeded positions

ONE_LOAD = """
import importlib.util, sys
spec = importlib.util.spec_from_file_location("loader", sys.argv[1])
module = importlib.util.module_from_spec(spec)
spec.loader.exec_module(module)
try:
    getattr(module, sys.argv[2])(sys.argv[3])
except (ValueError, OSError) as err:
    print(type(err).__name__ + ": " + str(err).replace("\\n", " "))
else:
    print("OK")
"""

PUBLIC_LOADS = """
import sys
from kornia_tpose.body.smpl import SMPL
from kornia_tpose.texture import TextureMapper
for path in sys.argv[1:]:
    print(path, end=" ", flush=True)
    try:
        if path.endswith(".obj"):
            TextureMapper.from_obj(path, 16)
        else:
            SMPL.from_file(path)
    except (ValueError, OSError) as err:
        print(type(err).__name__, flush=True)
    else:
        print("OK", flush=True)
"""


@pytest.fixture(scope="module")
def originals(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fuzz_originals")
    paths = write_synthetic_model(folder)
    pkl5 = folder / "protocol5.pkl"
    with open(pkl5, "wb") as handle:  # what pickle.dump(dict_of_arrays, f, protocol=5) writes
        pickle.dump(synthetic_smpl_arrays(), handle, protocol=5)
    return {"obj": paths.obj, "npz": paths.npz, "pkl": paths.pkl, "pkl5": pkl5}


def _damaged(source: Path, kind: str, folder: Path) -> list[Path]:
    data = source.read_bytes()
    out = []
    for fraction in TRUNCATIONS:
        path = folder / f"{kind}_cut{int(fraction * 100):02d}.{source.suffix[1:]}"
        path.write_bytes(data[: int(len(data) * fraction)])
        out.append(path)
    rng = np.random.default_rng(14)
    # anywhere (mostly array data), and in the structure: the first bytes (headers,
    # pickle opcodes) and the last ones (the zip's central directory)
    edge = min(300, len(data))
    positions = [*rng.integers(0, len(data), FLIPS - 6), *rng.integers(0, edge, 3),
                 *(len(data) - 1 - rng.integers(0, edge, 3))]
    for k, position in enumerate(positions):
        damaged = bytearray(data)
        damaged[position] ^= int(rng.integers(1, 256))
        path = folder / f"{kind}_flip{k}.{source.suffix[1:]}"
        path.write_bytes(bytes(damaged))
        out.append(path)
    return out


@pytest.fixture(scope="module")
def damaged(originals, tmp_path_factory):
    folder = tmp_path_factory.mktemp("fuzz_damaged")
    return {kind: _damaged(path, kind, folder) for kind, path in originals.items()}


def _load_alone(kind: str, path: Path) -> subprocess.CompletedProcess:
    module, function, _ = LOADER[kind]
    return subprocess.run([sys.executable, "-c", ONE_LOAD, str(module), function, str(path)],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("kind", list(LOADER))
def test_the_originals_load(originals, kind):
    result = _load_alone(kind, originals[kind])
    assert result.returncode == 0 and result.stdout.strip() == "OK", result


@pytest.mark.parametrize("kind", list(LOADER))
@pytest.mark.parametrize("case", range(len(TRUNCATIONS) + FLIPS))
def test_damaged_files_give_a_clear_error_never_a_crash(damaged, kind, case):
    path = damaged[kind][case]
    result = _load_alone(kind, path)
    assert result.returncode >= 0, f"{path.name}: crashed with signal {-result.returncode}"
    assert result.returncode == 0, f"{path.name}: {result.stderr[-2000:]}"
    verdict = result.stdout.strip()
    name = verdict.split(":", 1)[0]
    assert name == "OK" or name in LOADER[kind][2], f"{path.name}: {verdict}"
    if name != "OK":
        assert str(path) in verdict, f"{path.name}: the message names no file: {verdict}"
    if kind == "obj" and name != "OK" and "expected at least one face" not in verdict:
        assert f"{path}:" in verdict and verdict.split(f"{path}:", 1)[1][:1].isdigit(), (
            f"{path.name}: no file:line in {verdict}")


def test_public_loaders_never_crash_on_damaged_files(damaged):
    files = [str(p) for paths in damaged.values() for p in paths]
    result = subprocess.run([sys.executable, "-c", PUBLIC_LOADS, *files], capture_output=True,
                            text=True, timeout=600)
    last = result.stdout.strip().splitlines()[-1:] or [""]
    assert result.returncode >= 0, f"crashed with signal {-result.returncode} on {last[0]}"
    assert result.returncode == 0, result.stderr[-3000:]
    verdicts = dict(line.rsplit(" ", 1) for line in result.stdout.strip().splitlines())
    assert set(verdicts) == set(files)
    assert set(verdicts.values()) <= {"OK", "SMPLFileError", "UnsafePickleError", "OBJFileError"}
