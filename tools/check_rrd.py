#!/usr/bin/env python3
"""Check an `imps ... --rrd FILE` recording with the Rerun SDK of the crate's version
(`rerun-sdk==0.36.3`, tools/requirements.txt): what a user's own tools read, not our code.

1. `rerun rrd verify FILE` (the SDK's command line, beside this interpreter, else on PATH).
2. The file read back with `rerun.experimental.RrdReader`: one recording (application id
   `imps`) and a blueprint; the particle positions on `particles` at `--frames` distinct
   steps, each with `--particles` points and the fields `imps.Particle:pressure`,
   `:number_density`, `:velocity`, `:id`; the per-step series `stats/ppe_iterations`,
   `stats/ppe_residual`, `stats/max_speed`, `stats/dt` at each of `--steps` steps, on both
   the `step` and the `sim_time` timelines; per frame `stats/pressure_max`,
   `stats/pressure_mean` and `stats/kinetic_energy`; the wall (`LineStrips2D` in 2D,
   `Mesh3D` in 3D); the static run facts and, with `--precompute`, the dummy particles and
   the `C_m` nodes; with `--error TEXT` the `TextLog` on `run/log` with the run's error
   (and none without). With `--final-csv`, the last frame's positions, velocities and pressures
   must equal the run's `final.csv` row by row, matched by particle id (to float32).

Prints a JSON summary and exits 0 when every check passes, 1 (with the failures) otherwise.
Usage: check_rrd.py FILE --dimension D --frames N --steps S --particles P
                    [--final-csv PATH] [--precompute] [--error TEXT]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shutil
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

from rerun.experimental import RrdReader

PER_STEP = ["stats/ppe_iterations", "stats/ppe_residual", "stats/max_speed", "stats/dt"]
PER_FRAME = ["stats/pressure_max", "stats/pressure_mean", "stats/kinetic_energy"]


def rerun_cli() -> str:
    """The venv's `rerun` (next to this interpreter), else the one on PATH."""
    here = Path(sys.executable).parent / ("rerun.exe" if os.name == "nt" else "rerun")
    if here.exists():
        return str(here)
    found = shutil.which("rerun")
    if found is None:
        raise SystemExit("check_rrd.py: no `rerun` command (pip install rerun-sdk==0.36.3)")
    return found


def column(rb, name):
    i = rb.schema.get_field_index(name)
    return None if i < 0 else rb.column(i).to_pylist()


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("file")
    ap.add_argument("--dimension", type=int, required=True)
    ap.add_argument("--frames", type=int, required=True)
    ap.add_argument("--steps", type=int, required=True)
    ap.add_argument("--particles", type=int, required=True)
    ap.add_argument("--final-csv")
    ap.add_argument("--precompute", action="store_true")
    ap.add_argument("--error", help="text the run's error log (`run/log`) must contain")
    a = ap.parse_args()
    failures: list[str] = []

    def check(ok: bool, what: str) -> None:
        if not ok:
            failures.append(what)

    # CI=1: the Rerun CLI sends no usage analytics (it skips them on CI).
    verify = subprocess.run(
        [rerun_cli(), "rrd", "verify", a.file],
        capture_output=True,
        text=True,
        env={**os.environ, "CI": "1"},
    )
    check(
        verify.returncode == 0,
        f"`rerun rrd verify` exit {verify.returncode}: {verify.stderr.strip()[-2000:]}",
    )

    reader = RrdReader(a.file)
    recordings = reader.recordings()
    check(len(recordings) == 1, f"{len(recordings)} recordings, want 1")
    check(
        all(r.application_id == "imps" for r in recordings),
        f"application ids {[r.application_id for r in recordings]}",
    )
    check(len(reader.blueprints()) >= 1, "no blueprint")

    points = "Points2D" if a.dimension == 2 else "Points3D"
    # entity -> step -> row (a dict of column -> value); static entities -> row.
    temporal: dict[str, dict[int, dict]] = defaultdict(dict)
    times: dict[str, dict[int, float]] = defaultdict(dict)
    static: dict[str, dict] = defaultdict(dict)
    for chunk in reader.stream():
        rb = chunk.to_record_batch()
        names = [n for n in rb.schema.names if ":" in n]
        cols = {n: column(rb, n) for n in names}
        path = chunk.entity_path.lstrip("/")
        if chunk.is_static:
            for n in names:
                static[path][n] = cols[n][-1]
            continue
        steps = column(rb, "step")
        sim = rb.column(rb.schema.get_field_index("sim_time")).cast("int64").to_pylist() \
            if "sim_time" in rb.schema.names else [None] * rb.num_rows
        check(steps is not None, f"{path}: a chunk without the `step` timeline")
        if steps is None:
            continue
        for r, s in enumerate(steps):
            row = temporal[path].setdefault(s, {})
            for n in names:
                if cols[n][r] is not None:
                    row[n] = cols[n][r]
            if sim[r] is not None:
                times[path][s] = sim[r] * 1e-9

    frames = {
        s: row for s, row in temporal["particles"].items() if f"{points}:positions" in row
    }
    check(len(frames) == a.frames, f"{len(frames)} particle frames, want {a.frames}")
    for s, row in frames.items():
        n = len(row[f"{points}:positions"])
        check(n == a.particles, f"frame {s}: {n} points, want {a.particles}")
        for f in ["pressure", "number_density", "velocity", "id"]:
            v = row.get(f"imps.Particle:{f}")
            check(v is not None and len(v) == n, f"frame {s}: field {f} missing or short")
        check(len(row.get(f"{points}:colors", [])) == n, f"frame {s}: colours missing")
        check(s in times["particles"], f"frame {s}: no sim_time")

    for e in PER_STEP:
        got = sorted(temporal[e])
        check(len(got) == a.steps, f"{e}: {len(got)} steps, want {a.steps}")
        check(len(times[e]) == len(got), f"{e}: sim_time on {len(times[e])} of {len(got)} rows")
        vals = [temporal[e][s].get("Scalars:scalars") for s in got]
        check(all(v is not None and len(v) == 1 and math.isfinite(v[0]) for v in vals),
              f"{e}: a missing or non-finite value")
    if temporal["stats/dt"]:
        # sim_time grows by dt from step to step.
        st = sorted(temporal["stats/dt"])
        for s0, s1 in zip(st, st[1:]):
            dt = temporal["stats/dt"][s1]["Scalars:scalars"][0]
            gap = times["stats/dt"][s1] - times["stats/dt"][s0]
            check(abs(gap - dt) < 1e-6, f"sim_time step {s0}->{s1}: {gap} s, dt {dt} s")
    for e in PER_FRAME:
        check(sorted(temporal[e]) == sorted(frames), f"{e}: not logged at every frame")

    wall = list(temporal["wall"].values())
    if a.dimension == 2:
        strips = [len(r["LineStrips2D:strips"]) for r in wall if "LineStrips2D:strips" in r]
        check(bool(strips) and all(n > 0 for n in strips), "no 2D wall line strips")
    else:
        meshes = [r for r in wall if "Mesh3D:vertex_positions" in r]
        check(bool(meshes) and all(len(m.get("Mesh3D:triangle_indices", [])) > 0 for m in meshes),
              "no 3D wall mesh with triangles")

    check("TextDocument:text" in static["run/info"], "no static run/info")
    check("TextDocument:text" in static["run/case"], "no static run/case")
    if a.precompute:
        for e in ["precompute/dummies", "precompute/c_m"]:
            check(len(static[e].get(f"{points}:positions", [])) > 0, f"no static {e}")
        check(len(static["precompute/c_m"].get("imps.CorrectionNode:c_m", [])) ==
              len(static["precompute/c_m"].get(f"{points}:positions", [])), "c_m values")

    logs = [t for row in temporal["run/log"].values() for t in row.get("TextLog:text", [])]
    if a.error is not None:
        check(any(a.error in t for t in logs), f"no run/log entry with {a.error!r}: {logs}")
    else:
        check(not logs, f"unexpected run/log entries: {logs}")

    compared = 0
    if a.final_csv and frames:
        last = frames[max(frames)]
        with open(a.final_csv, newline="") as fh:
            rows = {int(r["id"]): r for r in csv.DictReader(fh)}
        axes = ["x", "y", "z"][: a.dimension]
        by_id = {i: k for k, i in enumerate(last["imps.Particle:id"])}
        check(set(by_id) == set(rows), "the last frame's ids differ from final.csv's")
        for i, r in rows.items():
            k = by_id.get(i)
            if k is None:
                continue
            pos = last[f"{points}:positions"][k]
            vel = last["imps.Particle:velocity"][k]
            p = last["imps.Particle:pressure"][k]
            for c, ax in enumerate(axes):
                close = lambda got, want: abs(got - want) <= 1e-6 * max(1.0, abs(want))
                check(close(pos[c], float(r[ax])), f"id {i}: {ax} {pos[c]} vs {r[ax]}")
                check(close(vel[c], float(r["v" + ax])), f"id {i}: v{ax} {vel[c]} vs {r['v' + ax]}")
            check(abs(p - float(r["p"])) <= 1e-9 * max(1.0, abs(float(r["p"]))),
                  f"id {i}: p {p} vs {r['p']}")
            compared += 1

    print(json.dumps({
        "file": a.file,
        "bytes": os.path.getsize(a.file),
        "frames": sorted(frames),
        "steps": len(temporal["stats/ppe_iterations"]),
        "wall_steps": sorted(temporal["wall"]),
        "param_rows": {e: len(rows) for e, rows in temporal.items() if e.startswith("stats/params/")},
        "recomputes": len(temporal["stats/recompute_seconds"]),
        "final_csv_rows_compared": compared,
        "failures": failures[:50],
    }))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
