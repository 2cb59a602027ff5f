"""Mean shift denoising of point-sampled surfaces (Hu, Peng, Forrest).

The Rust library behind the ``msdenoise`` command, for numpy arrays and
files:

- :func:`denoise` -- an (n, 3) array or a structured array of points (the
  layout PDAL's Python bindings hand out), denoised in memory;
- :func:`denoise_file` -- one file into another, as ``msdenoise denoise``;
- :func:`denoise_catalog` -- many files as one scan, as ``msdenoise denoise
  --out-dir``.

Keyword arguments are the command line's flags with ``_`` for ``-`` and
the same defaults; values may be spelled as on the command line
(``max_displacement="0.3m"``, ``memory="512M"``, ``classes="2,6"``).
Results are bit for bit the command's on the same points. The work runs
with the GIL released, on all cores (``threads=`` to choose).
"""

import json
import os
import uuid

import numpy as np

from . import _native

__all__ = ["denoise", "denoise_file", "denoise_catalog"]

_PARAMETERS = """
    Parameters of the method (the CLI's flags; ``None``: chosen from the data):

    method : str, default "meanshift"
        "meanshift" (the paper's), "trilateral", "bilateral" or "laplacian".
    k : int, optional
        Neighbourhood size [default: from the estimated noise-to-spacing
        ratio r: pi (3.5 r)^2, 24 to 128].
    iterations : int, optional
        Passes of the four steps [default: round(1 + r), 2 to 4].
    kernel : str, default "gaussian"
        Mean-shift kernel: "gaussian" or "epanechnikov".
    h_normal, h_curvature : float, optional
        Range bandwidths h_n and h_H [default: per pass, automatic].
    clustering : str, default "pairwise"
        Mode clustering: "pairwise" or "octree".
    mode_radius : float, default 2.0
        Mode-similarity radius, in local point spacings.
    sigma_spatial : float, default 1.0
    sigma_offset : float, default 1.5
    sigma_curvature : float, default 2.0
        The trilateral filter's kernel widths s_d, s_h (in spacings) and
        s_H (in units of h_H).
    max_shift_steps : int, default 20
    shift_epsilon : float, default 0.02
        Mean-shift step limit and convergence threshold.
    max_displacement : str or float, default "6sigma"
        The farthest a point may move: a length (0.3, "0.3m"), a multiple
        of the noise sigma ("6sigma") or "none" (or None). A point moved
        farther is an outlier, left where it is.
    volume_threshold : float or str, default 3
        Points whose neighbourhood spreads more than this many sigma off a
        surface are vegetation and not moved; "off" (or None): none.

    Selection (LiDAR; needs classes):

    classes : list of int or str, optional
        Denoise only these ASPRS classes, e.g. [2, 6] or "2,6" [default:
        the surface classes 2,6,9,10,11,17 when the points are classified,
        else every point].
    ignore_classes : list of int or str, default []
        Never denoise these classes.
    returns : str, default "all"
        "all", or "last" (last and single returns only).
    classify_noise : int or bool, optional
        Give outliers this class (True: 7, low noise).
    classify_only : bool, default False
        Move nothing; only classify outliers (implies classify_noise).

    New fields:

    write_segment : bool, default False
        The segment of similar mean-shift modes of each point.
    write_normal : bool, default False
        The filtered normal.
    write_displacement : bool, default False
        The distance each point moved.
    threads : int, optional
        Worker threads [default: all cores].
"""

_FILE_PARAMETERS = """
    Out of core (files only):

    memory : str or int, default "1G"
        Memory budget (e.g. "1G", "512M", bytes); inputs larger than fits
        are processed in tiles, with the same result.
    tmp_dir : str or path, optional
        Directory for the tiled engine's temp files [default: next to the
        output].
    page_cache : str or int, optional
        Trim the page cache of the input and temp files once they are larger
        than this together [default: the budget inside a container with a
        memory limit, else the memory available at the start].
    tile_points : int, optional
        Interior points per tile, forced (implies out_of_core).
    out_of_core : bool, default False
        Always use the tiled engine.
    temp_space : {"auto", "fast", "small"}, default "auto"
        What the tiled engine's passes read back from temp disk: "fast"
        stores each region's neighbour graph and the ranges once; "small"
        rebuilds them in every pass (less temp disk, more time; the same
        result); "auto" is fast where the temp directory has room for it.
"""


def _documented(extra):
    """Appends the shared parameter documentation (and ``extra``) to a
    function's docstring."""

    def add(f):
        f.__doc__ = f.__doc__ + _PARAMETERS + extra
        return f

    return add


def _lidar_field(points, name):
    """Field ``name`` of the structured array ``points`` as contiguous
    uint8, or None when it has no such field."""
    if name not in points.dtype.names:
        return None
    values = points[name]
    if values.dtype.kind not in "biu":
        raise TypeError(f"{name}: expected an integer field, got {values.dtype}")
    if values.size and (values.min() < 0 or values.max() > 255):
        raise ValueError(f"{name}: values must be between 0 and 255")
    return np.ascontiguousarray(values, dtype=np.uint8)


def _positions(points):
    """The (n, 3) float64 C-order positions of an (n, 3) array or of a
    structured array's X, Y, Z; the LiDAR fields of a structured array."""
    fields = {}
    if points.dtype.names is not None:
        missing = [f for f in "XYZ" if f not in points.dtype.names]
        if missing:
            raise ValueError(f"a structured array needs fields X, Y, Z; it has no {', '.join(missing)}")
        if points.ndim != 1:
            raise ValueError(f"expected a 1-D structured array, got shape {points.shape}")
        for f in "XYZ":
            if points[f].dtype.kind != "f":
                raise TypeError(
                    f"{f}: expected a floating-point field (coordinates), got {points[f].dtype}"
                    " (laspy's integer X, Y, Z are scaled: use las.x, las.y, las.z)"
                )
        xyz = np.empty((points.shape[0], 3), dtype=np.float64)
        for a, f in enumerate("XYZ"):
            xyz[:, a] = points[f]
        for name in ("Classification", "ReturnNumber", "NumberOfReturns", "Withheld"):
            fields[name] = _lidar_field(points, name)
        return xyz, fields
    if points.dtype not in (np.float32, np.float64):
        raise TypeError(f"expected float32 or float64 points, got {points.dtype}")
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"expected an (n, 3) array, got shape {points.shape}")
    return np.ascontiguousarray(points, dtype=np.float64), fields


@_documented("")
def denoise(xyz, **params):
    """Denoises points in memory, as ``msdenoise denoise`` denoises a file
    holding them (bit for bit).

    xyz : numpy array
        An (n, 3) float64 or float32 array, or a structured array with
        floating-point fields X, Y, Z and, when present, Classification,
        ReturnNumber, NumberOfReturns and Withheld (PDAL's names), which
        the LiDAR selection reads as it reads a LAS file's.

    Returns ``(denoised, report)``: for an (n, 3) array a new (n, 3) array
    of its dtype; for a structured array a copy of it (same dtype) in which
    only X, Y, Z (and Classification, with ``classify_noise``) changed. The
    report is the dict ``--report`` writes. When new fields are asked for,
    a third element: a dict with ``"normal"`` ((n, 3) float64),
    ``"segment"`` (uint64 labels, the smallest point index of each segment;
    2**64 - 1 for points not denoised), ``"displacement"`` (float64),
    ``"noise"`` (bool: outliers, with ``write_noise=True``) and
    ``"classification"`` (uint8, with ``classify_noise`` when the array has
    no Classification field to hold it).

    write_noise : bool, default False
        Return each point's noise flag (arrays only).

    Raises TypeError or ValueError on a bad argument (the CLI's message).
    """
    points = np.asarray(xyz)
    positions, fields = _positions(points)
    out = _native.denoise(
        positions,
        fields.get("Classification"),
        fields.get("ReturnNumber"),
        fields.get("NumberOfReturns"),
        fields.get("Withheld"),
        params,
    )
    report = json.loads(out.pop("report"))
    moved = out.pop("positions")
    classification = out.pop("classification", None)
    if points.dtype.names is not None:
        denoised = points.copy()
        for a, f in enumerate("XYZ"):
            denoised[f] = moved[:, a]
        if classification is not None and "Classification" in points.dtype.names:
            denoised["Classification"] = classification
            classification = None
    else:
        denoised = moved.astype(points.dtype, copy=False)
    if classification is not None:
        out["classification"] = classification
    return (denoised, report, out) if out else (denoised, report)


@_documented(_FILE_PARAMETERS)
def denoise_file(src, dst, **params):
    """Denoises the file ``src`` into ``dst`` (.ply, .xyz, .txt, .las or
    .laz; the extension chooses the format), as ``msdenoise denoise src -o
    dst``: every byte but the positions (and the new fields) kept. Returns
    the report dict (``--report``).

    Raises OSError naming the file when a file cannot be read or written,
    TypeError or ValueError on a bad argument.
    """
    return json.loads(_native.denoise_file(src, dst, params))


@_documented(_FILE_PARAMETERS)
def denoise_catalog(paths, out_dir, client=None, suffix="", keep_going=False, resume=False, **params):
    """Denoises many files as one scan (a catalog of tiles), as ``msdenoise
    denoise PATHS... --out-dir OUT_DIR``: every point's neighbourhood
    reaches across file borders, one output per input in ``out_dir`` (its
    file name, ``suffix`` before the extension), byte for byte the
    command's.

    paths : path or list of paths
        Point files, or directories of them (their point files, by name).
    out_dir : path
        Created if needed.
    client : dask.distributed.Client, optional
        Run each file (with its halo) as one Dask task on the cluster's
        workers, which must see the same files (a shared file system). The
        catalog's plan (noise estimate, bandwidths, file bounds) is made
        here first; the outputs are the bytes of the run in process.
        [default: in this process]
    suffix : str, default ""
        Added to each output's file stem, e.g. "_clean".
    keep_going : bool, default False
        Leave out an input that cannot be read (in process: the others are
        denoised together) or whose output cannot be written, and finish
        the rest; with a client, a failed task is listed and the others
        finish.
    resume : bool, default False
        Skip the inputs whose output is complete (``--resume``: a record
        beside each output says from which input and parameters it came):
        run again after a failure, only what failed is computed, with the
        same bytes.

    Returns ``{"files": [report, ...], "failed": [{"input", "error"}, ...],
    "skipped": [output, ...]}`` (the CLI's ``--report``); with ``keep_going``
    check ``"failed"``: run again with ``resume=True`` to compute only those.
    """
    if isinstance(paths, (str, bytes, os.PathLike)):
        paths = [paths]
    paths = [os.fspath(p) for p in paths]
    out_dir = os.fspath(out_dir)
    if client is None:
        return json.loads(_native.denoise_catalog(paths, out_dir, suffix, keep_going, resume, params))
    if params.get("write_segment"):
        # The library refuses segment labels in a part (they are components
        # of the whole catalog): say so once, not in every task.
        raise ValueError("write_segment: segment labels are components of the whole catalog; "
                         "a Dask task (one file with its halo) cannot number them: run without client=")
    plan = _native.plan_catalog(paths, out_dir, suffix, params)
    inputs = [f["path"] for f in json.loads(plan)["files"]]
    futures = [
        client.submit(_catalog_part, paths, out_dir, plan, i, suffix, keep_going, resume, params,
                      key=f"msdenoise-{os.path.basename(p)}-{uuid.uuid4().hex[:8]}", pure=False)
        for i, p in enumerate(inputs)
    ]
    files, failed, skipped = [], [], []
    for path, future in zip(inputs, futures):
        try:
            part = future.result()
        except Exception as e:
            if not keep_going:
                raise
            failed.append({"input": path, "error": str(e)})
            continue
        files.extend(part["files"])
        failed.extend(part["failed"])
        skipped.extend(part["skipped"])
    return {"files": files, "failed": failed, "skipped": skipped}


def _catalog_part(paths, out_dir, plan, index, suffix, keep_going, resume, params):
    """One Dask task of :func:`denoise_catalog`: file ``index`` of the
    catalog, with the plan made by the caller (left alone when ``resume``
    finds its output complete)."""
    return json.loads(_native.catalog_part(paths, out_dir, plan, [index], suffix, keep_going, resume,
                                           params))
