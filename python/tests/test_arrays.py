"""msdenoise.denoise on arrays: what comes back (dtype, order, the fields
left alone), bit-for-bit equality with the CLI on a file of the same
points, the LiDAR selection of a structured array, and the GIL released
while it runs."""

import sys
import threading

import laspy
import numpy as np
import pytest

import msdenoise
from conftest import cube, ground_and_trees, read_ply, write_ply, xyz_of


def ply_of(xyz, dtype="f8"):
    """Structured x, y, z of an (n, 3) array, for write_ply."""
    a = np.zeros(len(xyz), dtype=[("x", dtype), ("y", dtype), ("z", dtype)])
    a["x"], a["y"], a["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    return a


def test_equals_the_cli_on_a_ply_of_the_same_points(tmp_path, cli):
    xyz = cube()
    write_ply(tmp_path / "in.ply", ply_of(xyz))
    cli("denoise", tmp_path / "in.ply", "-o", tmp_path / "out.ply", "-q", "--report", tmp_path / "r.json")
    out, report = msdenoise.denoise(xyz)
    assert np.array_equal(out, xyz_of(read_ply(tmp_path / "out.ply")))
    assert not np.array_equal(out, xyz), "nothing moved"
    import json
    expected = json.loads((tmp_path / "r.json").read_text())
    assert report.keys() == expected.keys()
    assert report["settings"] == expected["settings"]
    assert report["points"] == len(xyz) and report["engine"] == "in-memory"


def test_parameters_are_the_clis(tmp_path, cli):
    xyz = cube(seed=4)
    write_ply(tmp_path / "in.ply", ply_of(xyz))
    cli("denoise", tmp_path / "in.ply", "-o", tmp_path / "out.ply", "-q", "--k", "16", "--iterations", "3",
        "--method", "bilateral", "--max-displacement", "0.02m", "--volume-threshold", "off")
    out, report = msdenoise.denoise(xyz, k=16, iterations=3, method="bilateral", max_displacement="0.02m",
                                    volume_threshold=None)
    assert np.array_equal(out, xyz_of(read_ply(tmp_path / "out.ply")))
    assert report["settings"]["k"] == 16 and report["settings"]["iterations"] == 3


def test_new_fields_equal_the_clis(tmp_path, cli):
    xyz = cube(seed=5)
    write_ply(tmp_path / "in.ply", ply_of(xyz))
    cli("denoise", tmp_path / "in.ply", "-o", tmp_path / "out.ply", "-q", "--write-segment", "--write-normal",
        "--write-displacement")
    v = read_ply(tmp_path / "out.ply")
    out, _, fields = msdenoise.denoise(xyz, write_segment=True, write_normal=True, write_displacement=True,
                                       write_noise=True)
    assert np.array_equal(out, xyz_of(v))
    assert np.array_equal(fields["segment"], v["segment"].astype(np.uint64))
    normal = np.column_stack([v["nx"], v["ny"], v["nz"]])
    assert np.array_equal(fields["normal"].astype(normal.dtype), normal)
    assert np.array_equal(fields["displacement"].astype(v["displacement"].dtype), v["displacement"])
    assert fields["noise"].dtype == np.bool_ and fields["noise"].shape == (len(xyz),)
    assert set(fields) == {"segment", "normal", "displacement", "noise"}


def test_float32_points_equal_the_cli_on_float_properties(tmp_path, cli):
    xyz = cube(seed=6).astype(np.float32)
    write_ply(tmp_path / "in.ply", ply_of(xyz, "f4"))
    cli("denoise", tmp_path / "in.ply", "-o", tmp_path / "out.ply", "-q")
    v = read_ply(tmp_path / "out.ply")
    out, _ = msdenoise.denoise(xyz)
    assert out.dtype == np.float32
    assert np.array_equal(out, np.column_stack([v["x"], v["y"], v["z"]]))


def test_plain_array_round_trip():
    xyz = cube(seed=7)
    before = xyz.copy()
    out, _ = msdenoise.denoise(xyz)
    assert out.dtype == np.float64 and out.shape == xyz.shape and out.flags.c_contiguous
    assert not np.shares_memory(out, xyz)
    assert np.array_equal(xyz, before), "the input changed"
    # Fortran order and a strided view hold the same points: the same result.
    assert np.array_equal(msdenoise.denoise(np.asfortranarray(xyz))[0], out)
    wide = np.zeros((len(xyz), 4))
    wide[:, :3] = xyz
    assert np.array_equal(msdenoise.denoise(wide[:, :3])[0], out)


def test_structured_array_changes_only_x_y_z():
    xyz = cube(seed=8)
    rng = np.random.default_rng(0)
    a = np.zeros(len(xyz), dtype=[("Intensity", "<u2"), ("X", "<f8"), ("Y", "<f8"), ("Z", "<f8"),
                                  ("GpsTime", "<f8"), ("Red", "<u2")])
    a["X"], a["Y"], a["Z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    a["Intensity"], a["Red"] = rng.integers(0, 65535, len(a)), rng.integers(0, 65535, len(a))
    a["GpsTime"] = rng.random(len(a))
    a["GpsTime"][::7] = np.nan
    before = a.copy()
    out, _ = msdenoise.denoise(a)
    assert out.dtype == a.dtype and out.shape == a.shape
    assert not np.shares_memory(out, a)
    assert a.tobytes() == before.tobytes(), "the input changed"
    for f in ("Intensity", "GpsTime", "Red"):
        assert out[f].tobytes() == a[f].tobytes(), f
    plain, _ = msdenoise.denoise(xyz)
    assert np.array_equal(np.column_stack([out["X"], out["Y"], out["Z"]]), plain)


def lidar_file(tmp_path):
    """The scene written as a LAS file (millimetre scale) and read back as
    the structured array of its points: the same coordinates the CLI reads."""
    a = ground_and_trees()
    header = laspy.LasHeader(point_format=1, version="1.2")
    header.scales, header.offsets = np.array([0.001] * 3), np.array([0.0] * 3)
    las = laspy.LasData(header)
    las.x, las.y, las.z = a["X"], a["Y"], a["Z"]
    las.intensity, las.classification = a["Intensity"], a["Classification"]
    las.return_number, las.number_of_returns = a["ReturnNumber"], a["NumberOfReturns"]
    las.gps_time = a["GpsTime"]
    las.write(tmp_path / "scene.las")
    back = laspy.read(tmp_path / "scene.las")
    a["X"], a["Y"], a["Z"] = back.x, back.y, back.z
    return tmp_path / "scene.las", a


def test_structured_selection_by_class_equals_the_cli_on_las(tmp_path, cli):
    path, a = lidar_file(tmp_path)
    cli("denoise", path, "-o", tmp_path / "out.ply", "-q", "--classify-noise")
    v = read_ply(tmp_path / "out.ply")
    out, report, = msdenoise.denoise(a, classify_noise=True)
    assert np.array_equal(np.column_stack([out["X"], out["Y"], out["Z"]]), xyz_of(v))
    assert np.array_equal(out["Classification"], v["classification"])
    ground = a["Classification"] == 2
    assert not np.array_equal(out["Z"][ground], a["Z"][ground]), "the ground was not denoised"
    for f in "XYZ":
        assert np.array_equal(out[f][~ground], a[f][~ground]), "a point of another class moved"
    assert report["selection"]["selected"] == ground.sum()


def test_structured_selection_follows_classes_and_returns(tmp_path, cli):
    path, a = lidar_file(tmp_path)
    cli("denoise", path, "-o", tmp_path / "out.ply", "-q", "--classes", "2,5", "--returns", "last")
    out, report = msdenoise.denoise(a, classes=[2, 5], returns="last")
    assert np.array_equal(np.column_stack([out["X"], out["Y"], out["Z"]]), xyz_of(read_ply(tmp_path / "out.ply")))
    chosen = np.isin(a["Classification"], [2, 5]) & (a["ReturnNumber"] >= a["NumberOfReturns"])
    assert report["selection"]["selected"] == chosen.sum()
    for f in "XYZ":
        assert np.array_equal(out[f][~chosen], a[f][~chosen])


def test_the_gil_is_released_while_it_runs():
    # With a switch interval far longer than the call, the main thread runs
    # while the other is in denoise only if the call released the GIL: a
    # thread holding it is asked to give it up only after the interval.
    xyz = cube(n=4000, seed=9)
    # A first call imports numpy's C API, and an import lets other threads run.
    msdenoise.denoise(xyz)
    counter, seen = [0], []
    done = threading.Event()

    def work():
        before = counter[0]
        msdenoise.denoise(xyz)
        seen.append(counter[0] - before)
        done.set()

    interval = sys.getswitchinterval()
    sys.setswitchinterval(3.0)
    try:
        t = threading.Thread(target=work)
        t.start()
        while not done.is_set():
            counter[0] += 1
        t.join()
    finally:
        sys.setswitchinterval(interval)
    assert seen[0] > 0, "the main thread never ran while denoise did"


def test_classify_only_moves_nothing_and_flags_as_classify_noise(tmp_path):
    _, a = lidar_file(tmp_path)
    flagged, _ = msdenoise.denoise(a, classify_noise=True)
    only, report = msdenoise.denoise(a, classify_only=True)
    for f in "XYZ":
        assert only[f].tobytes() == a[f].tobytes()
    assert np.array_equal(only["Classification"], flagged["Classification"])
    assert (only["Classification"] == 7).sum() == report["surface"]["outlier"] + report["surface"]["capped"] > 0


def test_threads_change_nothing_but_the_report():
    xyz = cube(seed=12)
    one, report = msdenoise.denoise(xyz, threads=1)
    assert report["threads"] == 1
    assert np.array_equal(one, msdenoise.denoise(xyz)[0])
