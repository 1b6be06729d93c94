#!/usr/bin/env python3
"""Read the ParaView files of `imps run --vtu DIR` (docs/logs.md, "ParaView files") with a
reader this project did not write, meshio, and check them: the `.pvd` time index lists
`.vtu` files in order of increasing time; each file holds N points (float64, 3 components;
in 2D z = 0) as N VTK_VERTEX cells, the point data `velocity` (float64, 3 components),
`pressure`, `number_density` (float64), `free_surface` (uint8, 0 or 1), `id` (uint32, each
once), and the field data `TimeValue` (the `.pvd` entry's time) and `step`.

Prints a JSON summary on stdout (with `--dump-last`, also the last frame's arrays, every
float as the integer of its IEEE 754 bits) and exits 1 when a check failed (the failures are in the summary's `errors`). tests/vtu.rs runs it.

Usage: tools/check_vtu.py DIR/CASE.pvd --dimension D [--dump-last]
"""

import argparse
import json
import os
import sys
import xml.etree.ElementTree as ET

import meshio
import numpy as np

POINT_DATA = {
    "velocity": ("float64", 3),
    "pressure": ("float64", 1),
    "number_density": ("float64", 1),
    "free_surface": ("uint8", 1),
    "id": ("uint32", 1),
}


def read_pvd(path):
    """The (time, file path) entries of a `.pvd` (paths relative to it resolved)."""
    root = ET.parse(path).getroot()
    if root.tag != "VTKFile" or root.get("type") != "Collection":
        raise ValueError(f"{path}: not a VTK Collection file")
    base = os.path.dirname(path)
    return [
        (float(ds.get("timestep")), os.path.join(base, ds.get("file")))
        for ds in root.iter("DataSet")
    ]


def check_frame(path, time, dimension, errors):
    """Check one `.vtu`; return its summary and the mesh."""
    m = meshio.read(path)
    n = len(m.points)
    name = os.path.basename(path)

    def fail(msg):
        errors.append(f"{name}: {msg}")

    if m.points.dtype != np.float64 or m.points.shape != (n, 3):
        fail(f"points are {m.points.dtype} {m.points.shape}, not float64 ({n}, 3)")
    if dimension == 2 and np.any(m.points[:, 2] != 0.0):
        fail("2D points with z != 0")
    blocks = [(c.type, c.data.shape) for c in m.cells]
    if blocks != [("vertex", (n, 1))] or not np.array_equal(
        m.cells[0].data[:, 0], np.arange(n)
    ):
        fail(f"cells are {blocks}, not one vertex per point in order")
    arrays = {}
    for key, value in m.point_data.items():
        arrays[key] = [str(value.dtype), list(value.shape)]
    if set(arrays) != set(POINT_DATA):
        fail(f"point data {sorted(arrays)}, not {sorted(POINT_DATA)}")
    for key, (dtype, comps) in POINT_DATA.items():
        a = m.point_data.get(key)
        if a is None:
            continue
        shape = (n, comps) if comps > 1 else (n,)
        if str(a.dtype) != dtype or a.shape != shape:
            fail(f"`{key}` is {a.dtype} {a.shape}, not {dtype} {shape}")
    v = m.point_data.get("velocity")
    if dimension == 2 and v is not None and np.any(v[:, 2] != 0.0):
        fail("2D velocity with vz != 0")
    fs = m.point_data.get("free_surface")
    if fs is not None and not np.all((fs == 0) | (fs == 1)):
        fail("free_surface values other than 0 and 1")
    ids = m.point_data.get("id")
    if ids is not None and len(np.unique(ids)) != n:
        fail("ids repeat")
    tv = m.field_data.get("TimeValue")
    if tv is None or tv.shape != (1,) or float(tv[0]) != time:
        fail(f"field data TimeValue {tv} is not the .pvd time {time!r}")
    step = m.field_data.get("step")
    summary = {
        "file": name,
        "time": time,
        "step": int(step[0]) if step is not None and step.shape == (1,) else None,
        "points": n,
        "cells": {t: s[0] for t, s in blocks},
        "surface_count": int(fs.sum()) if fs is not None else None,
        "point_data": arrays,
        "field_data": sorted(m.field_data),
    }
    return summary, m


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pvd")
    ap.add_argument("--dimension", type=int, choices=(2, 3), required=True)
    ap.add_argument("--dump-last", action="store_true")
    args = ap.parse_args()
    errors = []
    entries = read_pvd(args.pvd)
    if not entries:
        errors.append(f"{args.pvd}: no DataSet entries")
    times = [t for t, _ in entries]
    if any(b <= a for a, b in zip(times, times[1:])):
        errors.append(f"{args.pvd}: times do not increase: {times}")
    frames, last = [], None
    for time, path in entries:
        summary, last = check_frame(path, time, args.dimension, errors)
        frames.append(summary)
    out = {"pvd": args.pvd, "meshio": meshio.__version__, "frames": frames, "errors": errors}
    if args.dump_last and last is not None:
        # Floats as their IEEE 754 bits (a JSON reader may round a decimal), ints as ints.
        def plain(a):
            return (a.view(np.uint64) if a.dtype == np.float64 else a).tolist()

        out["last"] = {
            "points": plain(last.points),
            **{k: plain(last.point_data[k]) for k in POINT_DATA if k in last.point_data},
        }
    json.dump(out, sys.stdout)
    print()
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
