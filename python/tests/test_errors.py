"""Bad arguments raise TypeError or ValueError with the CLI's message; file
errors raise OSError naming the file."""

import numpy as np
import pytest

import msdenoise
from conftest import cube


def cli_error(cli, *flags):
    """The CLI's message for these flags on a cloud (its stderr)."""
    r = cli("denoise", "in.ply", "-o", "out.ply", *flags, check=False)
    assert r.returncode != 0
    return r.stderr


@pytest.mark.parametrize("flag,value,says", [
    ("max_displacement", "far", '"far" is not a distance (examples: 0.3, 0.3m, 6sigma, none)'),
    ("max_displacement", -1, '"-1": the distance must be positive'),
    ("volume_threshold", "lots", '"lots" is not a positive number or off'),
    ("memory", "huge", '"huge" is not a size (examples: 1G, 512M, 100000000)'),
])
def test_value_errors_are_the_clis(flag, value, says, cli, tmp_path):
    call = msdenoise.denoise_file if flag == "memory" else msdenoise.denoise
    args = (tmp_path / "in.ply", tmp_path / "out.ply") if flag == "memory" else (cube(n=100),)
    with pytest.raises(ValueError) as e:
        call(*args, **{flag: value})
    assert says in str(e.value)
    assert says in cli_error(cli, f"--{flag.replace('_', '-')}={value}")


def test_a_bad_choice_lists_the_possible_values(cli):
    with pytest.raises(ValueError) as e:
        msdenoise.denoise(cube(n=100), method="median")
    assert "meanshift, trilateral, bilateral, laplacian" in str(e.value)
    assert "meanshift, trilateral, bilateral, laplacian" in cli_error(cli, "--method", "median")


def test_library_checks_raise_value_error_with_the_clis_message(cli, tmp_path):
    from conftest import write_ply
    xyz = cube(n=500)
    a = np.zeros(len(xyz), dtype=[("x", "f8"), ("y", "f8"), ("z", "f8")])
    a["x"], a["y"], a["z"] = xyz.T
    write_ply(tmp_path / "in.ply", a)
    for kwargs, flags in [
        ({"k": 0}, ["--k", "0"]),
        ({"write_segment": True, "method": "laplacian"}, ["--write-segment", "--method", "laplacian"]),
        ({"classes": [2]}, ["--classes", "2"]),
    ]:
        with pytest.raises(ValueError) as e:
            msdenoise.denoise(xyz, **kwargs)
        r = cli("denoise", tmp_path / "in.ply", "-o", tmp_path / "out.ply", *flags, check=False)
        assert r.returncode == 1
        message = str(e.value).replace("<array>", str(tmp_path / "in.ply"))
        assert message in r.stderr, (message, r.stderr)


def test_bad_arrays():
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        msdenoise.denoise(np.zeros((10, 2)))
    with pytest.raises(TypeError, match="float32 or float64"):
        msdenoise.denoise(np.zeros((10, 3), dtype=np.int32))
    with pytest.raises(ValueError, match="no Z"):
        msdenoise.denoise(np.zeros(10, dtype=[("X", "f8"), ("Y", "f8")]))
    with pytest.raises(TypeError, match="floating-point"):
        msdenoise.denoise(np.zeros(10, dtype=[("X", "i4"), ("Y", "i4"), ("Z", "i4")]))
    bad = np.zeros(10, dtype=[("X", "f8"), ("Y", "f8"), ("Z", "f8"), ("Classification", "i4")])
    bad["Classification"][3] = 300
    with pytest.raises(ValueError, match="between 0 and 255"):
        msdenoise.denoise(bad)


def test_bad_keywords():
    xyz = cube(n=100)
    with pytest.raises(TypeError, match="unexpected keyword argument 'memory'"):
        msdenoise.denoise(xyz, memory="1G")
    with pytest.raises(TypeError, match="unexpected keyword argument 'colour'"):
        msdenoise.denoise(xyz, colour="red")
    with pytest.raises(TypeError, match="bool"):
        msdenoise.denoise(xyz, k=True)
    with pytest.raises(TypeError, match="expected a bool"):
        msdenoise.denoise(xyz, write_normal=1)
    with pytest.raises(ValueError, match="invalid value 'many' for 'k'"):
        msdenoise.denoise(xyz, k="many")


def test_file_errors_raise_oserror_naming_the_file(tmp_path):
    missing = tmp_path / "missing.ply"
    with pytest.raises(FileNotFoundError) as e:
        msdenoise.denoise_file(missing, tmp_path / "out.ply")
    assert e.value.filename == str(missing) and str(missing) in str(e.value)
    broken = tmp_path / "broken.ply"
    broken.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty double x\nend_header\n")
    with pytest.raises(OSError) as e:
        msdenoise.denoise_file(broken, tmp_path / "out.ply")
    assert e.value.filename == str(broken)
    with pytest.raises(ValueError, match="unknown point format"):
        msdenoise.denoise_file(tmp_path / "in.ply", tmp_path / "out.obj")


def test_numpy_scalars_are_numbers():
    xyz = cube(n=300)
    a, ra = msdenoise.denoise(xyz, k=np.int64(10), mode_radius=np.float32(2.0), iterations=np.uint8(1))
    b, rb = msdenoise.denoise(xyz, k=10, mode_radius=2.0, iterations=1)
    assert np.array_equal(a, b) and ra["settings"] == rb["settings"]
    with pytest.raises(TypeError, match="bool"):
        msdenoise.denoise(xyz, k=np.bool_(True))
