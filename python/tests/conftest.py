"""Shared fixtures of the package's tests: the CLI to compare with, test
clouds made here from a fixed seed, and a binary PLY reader and writer
(the CLI reads and writes doubles exactly, so the comparisons are exact)."""

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

_PLY_TYPES = {
    "char": "i1", "uchar": "u1", "short": "<i2", "ushort": "<u2", "int": "<i4", "uint": "<u4",
    "float": "<f4", "double": "<f8", "int8": "i1", "uint8": "u1", "int16": "<i2",
    "uint16": "<u2", "int32": "<i4", "uint32": "<u4", "float32": "<f4", "float64": "<f8",
    "long long": "<i8", "unsigned long long": "<u8", "int64": "<i8", "uint64": "<u8",
}
_NUMPY_TO_PLY = {"u1": "uchar", "i1": "char", "u2": "ushort", "i2": "short", "u4": "uint",
                 "i4": "int", "f4": "float", "f8": "double"}


def write_ply(path, fields):
    """Writes a binary little-endian PLY whose vertex properties are the
    structured array ``fields``' fields, in order."""
    names = fields.dtype.names
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {len(fields)}"]
    dtype = []
    for n in names:
        code = fields.dtype[n].str[1:]
        header.append(f"property {_NUMPY_TO_PLY[code]} {n}")
        dtype.append((n, "<" + code))
    header.append("end_header")
    with open(path, "wb") as f:
        f.write(("\n".join(header) + "\n").encode())
        f.write(fields.astype(dtype).tobytes())


def read_ply(path):
    """The vertices of a binary little-endian PLY, as a structured array
    named by its properties."""
    data = Path(path).read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    dtype, count = [], None
    for line in data[:end].decode().splitlines():
        words = line.split()
        if words[:2] == ["element", "vertex"]:
            count = int(words[2])
        elif words[:1] == ["property"]:
            dtype.append((words[-1], _PLY_TYPES[" ".join(words[1:-1])]))
        elif words[:1] == ["format"]:
            assert words[1] == "binary_little_endian", line
    return np.frombuffer(data, dtype=dtype, count=count, offset=end)


def xyz_of(vertices):
    """The (n, 3) float64 positions of PLY vertices."""
    return np.column_stack([vertices["x"], vertices["y"], vertices["z"]]).astype(np.float64)


def cube(n=6000, noise=0.005, seed=1):
    """Points on the surface of a unit cube (sharp edges and corners) with
    Gaussian noise: an (n, 3) float64 array."""
    rng = np.random.default_rng(seed)
    p = rng.random((n, 3))
    axis = rng.integers(0, 3, n)
    p[np.arange(n), axis] = rng.integers(0, 2, n)
    return p + rng.normal(0.0, noise, (n, 3))


def ground_and_trees(n=6000, seed=2):
    """A LiDAR-like scene as PDAL lays it out: a noisy ground plane (class 2),
    scattered tree points above it (class 5, several returns a pulse), a
    few isolated outliers (class 1) and ground points 3 m below the ground
    (class 2: outliers the selection lets through)."""
    rng = np.random.default_rng(seed)
    dtype = [("X", "f8"), ("Y", "f8"), ("Z", "f8"), ("Intensity", "u2"), ("ReturnNumber", "u1"),
             ("NumberOfReturns", "u1"), ("Classification", "u1"), ("GpsTime", "f8")]
    a = np.zeros(n, dtype=dtype)
    a["X"], a["Y"] = rng.random(n) * 30, rng.random(n) * 30
    kind = rng.random(n)
    ground, tree = kind < 0.7, (kind >= 0.7) & (kind < 0.98)
    a["Z"] = np.where(ground, 0.1 * a["X"] + rng.normal(0, 0.03, n), 2 + 8 * rng.random(n))
    a["Z"][~ground & ~tree] += 20
    # Multipath: ground points 3 m below the ground, classed as ground.
    a["Z"][np.flatnonzero(ground)[::200]] -= 3
    a["Classification"] = np.where(ground, 2, np.where(tree, 5, 1))
    a["NumberOfReturns"] = np.where(tree, 3, 1)
    a["ReturnNumber"] = np.where(tree, rng.integers(1, 4, n), 1)
    a["Intensity"] = rng.integers(0, 65535, n)
    a["GpsTime"] = rng.random(n) * 1e5
    return a


@pytest.fixture(scope="session")
def cli():
    """Runs the built ``msdenoise`` (MSDENOISE_BIN_DIR, as python/run_tests.sh
    sets it): ``cli("denoise", ...)`` returns the completed process and
    raises on a non-zero exit unless ``check=False``."""
    bin_dir = os.environ.get("MSDENOISE_BIN_DIR")
    if not bin_dir or not (Path(bin_dir) / "msdenoise").is_file():
        raise RuntimeError("set MSDENOISE_BIN_DIR to the directory of the release msdenoise binary "
                           "(python/run_tests.sh does)")
    exe = str(Path(bin_dir) / "msdenoise")

    def run(*args, check=True):
        return subprocess.run([exe, *map(str, args)], check=check, capture_output=True, text=True)

    return run
