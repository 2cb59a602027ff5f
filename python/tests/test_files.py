"""msdenoise.denoise_file and msdenoise.denoise_catalog (in process): the
CLI's bytes and the CLI's report."""

import json

import numpy as np
import pytest

import msdenoise
from conftest import cube, write_ply


def cube_files(tmp_path, parts=3):
    """A cube cloud cut into ``parts`` PLY files along x (a catalog of tiles)."""
    xyz = cube(n=9000, seed=11)
    order = np.argsort(xyz[:, 0], kind="stable")
    paths = []
    for i, idx in enumerate(np.array_split(order, parts)):
        a = np.zeros(len(idx), dtype=[("x", "f8"), ("y", "f8"), ("z", "f8"), ("quality", "u1")])
        a["x"], a["y"], a["z"] = xyz[idx].T
        a["quality"] = np.arange(len(idx)) % 251
        paths.append(tmp_path / f"tile{i}.ply")
        write_ply(paths[-1], a)
    return paths


def test_denoise_file_writes_the_clis_bytes(tmp_path, cli):
    src = cube_files(tmp_path, parts=1)[0]
    flags = ["--write-segment", "--classify-noise", "--out-of-core", "--tile-points", "3000"]
    cli("denoise", src, "-o", tmp_path / "cli.ply", "-q", "--report", tmp_path / "cli.json", *flags)
    report = msdenoise.denoise_file(src, tmp_path / "py.ply", write_segment=True, classify_noise=True,
                                    out_of_core=True, tile_points=3000)
    assert (tmp_path / "py.ply").read_bytes() == (tmp_path / "cli.ply").read_bytes()
    expected = json.loads((tmp_path / "cli.json").read_text())
    assert report.keys() == expected.keys()
    assert report["engine"] == "tiled" and report["settings"] == expected["settings"]
    assert report["output"] == str(tmp_path / "py.ply")


def test_a_small_temp_space_writes_the_same_bytes(tmp_path):
    src = cube_files(tmp_path, parts=1)[0]
    fast = msdenoise.denoise_file(src, tmp_path / "fast.ply", out_of_core=True, tile_points=3000,
                                  temp_space="fast")
    small = msdenoise.denoise_file(src, tmp_path / "small.ply", out_of_core=True, tile_points=3000,
                                   temp_space="small")
    assert (tmp_path / "small.ply").read_bytes() == (tmp_path / "fast.ply").read_bytes()
    assert small["tiled"]["regions_rebuilt"] and not fast["tiled"]["regions_rebuilt"]
    with pytest.raises(ValueError, match="possible values: auto, fast, small"):
        msdenoise.denoise_file(src, tmp_path / "bad.ply", temp_space="tiny")


def test_denoise_file_converts_formats_as_the_cli_does(tmp_path, cli):
    src = cube_files(tmp_path, parts=1)[0]
    cli("denoise", src, "-o", tmp_path / "cli.xyz", "-q", "--memory", "512M")
    msdenoise.denoise_file(str(src), str(tmp_path / "py.xyz"), memory="512M")
    assert (tmp_path / "py.xyz").read_bytes() == (tmp_path / "cli.xyz").read_bytes()


def test_catalog_in_process_equals_the_clis_catalog(tmp_path, cli):
    paths = cube_files(tmp_path)
    cli("denoise", *paths, "--out-dir", tmp_path / "cli", "--suffix", "_clean", "-q",
        "--report", tmp_path / "cli.json")
    report = msdenoise.denoise_catalog(paths, tmp_path / "py", suffix="_clean")
    for p in paths:
        name = p.stem + "_clean.ply"
        assert (tmp_path / "py" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes(), name
    expected = json.loads((tmp_path / "cli.json").read_text())
    assert [r["points"] for r in report["files"]] == [r["points"] for r in expected["files"]]
    assert report["failed"] == [] == expected["failed"]
    # One scan: the tiles together differ from each denoised alone.
    alone = msdenoise.denoise_catalog(paths[:1], tmp_path / "alone", suffix="_clean")
    assert alone["files"][0]["points"] == report["files"][0]["points"]
    name = paths[0].stem + "_clean.ply"
    assert (tmp_path / "alone" / name).read_bytes() != (tmp_path / "py" / name).read_bytes()


def test_catalog_of_a_directory_with_keep_going(tmp_path, cli):
    paths = cube_files(tmp_path)
    (tmp_path / "tiles").mkdir()
    for p in paths:
        p.rename(tmp_path / "tiles" / p.name)
    (tmp_path / "tiles" / "tile1.ply").write_bytes(b"ply\nformat binary_little_endian 1.0\nend_header\n")
    r = cli("denoise", tmp_path / "tiles", "--out-dir", tmp_path / "cli", "--keep-going", "-q", check=False)
    assert r.returncode == 1
    report = msdenoise.denoise_catalog(tmp_path / "tiles", tmp_path / "py", keep_going=True)
    assert [f["input"] for f in report["failed"]] == [str(tmp_path / "tiles" / "tile1.ply")]
    for name in ("tile0.ply", "tile2.ply"):
        assert (tmp_path / "py" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes(), name


def test_catalog_on_a_dask_cluster_equals_the_clis_catalog(tmp_path, cli):
    from dask.distributed import Client, LocalCluster

    paths = cube_files(tmp_path)
    cli("denoise", *paths, "--out-dir", tmp_path / "cli", "--write-normal", "-q")
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster, Client(cluster) as client:
        report = msdenoise.denoise_catalog(paths, tmp_path / "dask", client=client, write_normal=True)
        # A task that fails (its output path is a directory) is listed, the
        # others finish; without keep_going its error is raised.
        (tmp_path / "bad" / paths[1].name).mkdir(parents=True)
        with pytest.raises(OSError):
            msdenoise.denoise_catalog(paths, tmp_path / "bad", client=client, write_normal=True)
        partial = msdenoise.denoise_catalog(paths, tmp_path / "bad", client=client, write_normal=True,
                                            keep_going=True)
        with pytest.raises(ValueError, match="segment"):
            msdenoise.denoise_catalog(paths, tmp_path / "seg", client=client, write_segment=True)
    assert [r["input"] for r in report["files"]] == [str(p) for p in paths]
    assert report["failed"] == []
    for p in paths:
        assert (tmp_path / "dask" / p.name).read_bytes() == (tmp_path / "cli" / p.name).read_bytes(), p.name
    assert [f["input"] for f in partial["failed"]] == [str(paths[1])]
    for p in (paths[0], paths[2]):
        assert (tmp_path / "bad" / p.name).read_bytes() == (tmp_path / "cli" / p.name).read_bytes(), p.name
    # The failed file retried with resume: only it is computed, the same bytes.
    (tmp_path / "bad" / paths[1].name).rmdir()
    before = [(tmp_path / "bad" / p.name).stat().st_mtime_ns for p in (paths[0], paths[2])]
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster, Client(cluster) as client:
        retried = msdenoise.denoise_catalog(paths, tmp_path / "bad", client=client, write_normal=True,
                                            resume=True)
    assert [r["input"] for r in retried["files"]] == [str(paths[1])]
    assert sorted(retried["skipped"]) == sorted(str(tmp_path / "bad" / p.name) for p in (paths[0], paths[2]))
    assert [(tmp_path / "bad" / p.name).stat().st_mtime_ns for p in (paths[0], paths[2])] == before
    for p in paths:
        assert (tmp_path / "bad" / p.name).read_bytes() == (tmp_path / "cli" / p.name).read_bytes(), p.name


def test_catalog_resumed_in_process_recomputes_only_what_is_missing(tmp_path, cli):
    paths = cube_files(tmp_path)
    cli("denoise", *paths, "--out-dir", tmp_path / "cli", "-q")
    msdenoise.denoise_catalog(paths, tmp_path / "py")
    (tmp_path / "py" / paths[2].name).unlink()
    report = msdenoise.denoise_catalog(paths, tmp_path / "py", resume=True)
    assert [r["input"] for r in report["files"]] == [str(paths[2])]
    assert len(report["skipped"]) == 2
    for p in paths:
        assert (tmp_path / "py" / p.name).read_bytes() == (tmp_path / "cli" / p.name).read_bytes(), p.name
