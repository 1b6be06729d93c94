#!/usr/bin/env python3
"""Example controller for `imps serve`, written against the documented key space only
(docs/zenoh.md), with the `eclipse-zenoh` package and Foxglove's published protobuf
schemas (`foxglove-schemas-protobuf`); nothing from this project.

It subscribes to `imps/<NAME>/frame`, decodes each `foxglove.PointCloud`, prints what it
sees (step, time, particle count, pressure and number-density ranges, the wall parameter
the frame was computed with), and oscillates a wall parameter: it puts a new value on
`imps/<NAME>/param/<PARAM>` once the previous one shows in a frame, moving it between the
value at the start and that plus `--amplitude` (the k-th put is
`v0 + A (1 - cos(2 pi k / period)) / 2`; a negative amplitude moves it the other way). It
measures the latency from each put to the arrival of the first frame that reflects it
(every frame's attachment is read for that), and keeps up with a fast server by decoding
only the newest frame (and, while a put waits to show, not reading its columns). The
summary gives the latencies' median and largest, also separately for the puts that raise
the parameter and those that lower it, and the server's own figure from its stats
(`put_to_frame`: from the put's arrival to the frame's publication). With
`--check-errors` it first puts a malformed value and expects the rejection on
`imps/<NAME>/error`.

    imps serve cases/piston_tank.toml --set 'schedule=[]' --listen tcp/127.0.0.1:7447 &
    python3 tools/zenoh_controller.py --connect tcp/127.0.0.1:7447 --name piston_tank \
        --param piston --amplitude 0.002 --period 12 --frames 40

Exit status 0 when it saw `--frames` frames and at least one put reflected in a frame.
"""

import argparse
import json
import math
import queue
import struct
import sys
import time

import zenoh
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud

SIZES = {
    PackedElementField.UINT8: "B",
    PackedElementField.INT8: "b",
    PackedElementField.UINT16: "H",
    PackedElementField.INT16: "h",
    PackedElementField.UINT32: "I",
    PackedElementField.INT32: "i",
    PackedElementField.FLOAT32: "f",
    PackedElementField.FLOAT64: "d",
}


def decode(payload, columns=True):
    """A PointCloud, its point count and its columns by field name (none unless `columns`:
    reading them point by point is the slow part)."""
    pc = PointCloud()
    pc.ParseFromString(payload)
    stride = pc.point_stride
    n = len(pc.data) // stride if stride else 0
    cols = {}
    for f in pc.fields if columns else ():
        fmt = "<" + SIZES[f.type]
        cols[f.name] = [struct.unpack_from(fmt, pc.data, i * stride + f.offset)[0] for i in range(n)]
    return pc, n, cols


def median_ms(values):
    """The median of `values` (seconds) in milliseconds, None if there are none."""
    if not values:
        return None
    v = sorted(values)
    m = len(v) // 2
    return 1e3 * (v[m] if len(v) % 2 else 0.5 * (v[m - 1] + v[m]))


def open_session(connect):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def get_json(session, key, payload=None, timeout=10.0):
    for reply in session.get(key, payload=payload, timeout=timeout):
        if reply.ok is not None:
            return json.loads(reply.ok.payload.to_string())
        raise RuntimeError(f"{key}: error reply {reply.err.payload.to_string()}")
    raise RuntimeError(f"{key}: no reply")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--connect", action="append", required=True, help="Zenoh endpoint, e.g. tcp/127.0.0.1:7447")
    ap.add_argument("--name", required=True, help="the server's NAME (imps/NAME/...)")
    ap.add_argument("--param", required=True, help="the wall parameter to oscillate")
    ap.add_argument("--amplitude", type=float, default=0.002)
    ap.add_argument("--period", type=float, default=12.0, help="puts per oscillation")
    ap.add_argument("--frames", type=int, default=20, help="frames to see before ending")
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds to wait for a frame")
    ap.add_argument("--check-errors", action="store_true", help="first put a malformed value")
    args = ap.parse_args()

    prefix = f"imps/{args.name}"
    session = open_session(args.connect)
    frames = queue.Queue()
    errors = queue.Queue()
    stats = {}
    sub_frames = session.declare_subscriber(
        f"{prefix}/frame",
        lambda s: frames.put((time.monotonic(), s.payload.to_bytes(), str(s.encoding),
                              s.attachment.to_string() if s.attachment is not None else "{}")),
    )
    sub_errors = session.declare_subscriber(f"{prefix}/error", lambda s: errors.put(s.payload.to_string()))
    sub_stats = session.declare_subscriber(f"{prefix}/stats", lambda s: stats.update(json.loads(s.payload.to_string())))

    params = get_json(session, f"{prefix}/params")
    print(f"params: {json.dumps(params)}", flush=True)
    if args.param not in params:
        print(f"error: the server has no parameter `{args.param}`", file=sys.stderr)
        return 2
    center = params[args.param]["value"]
    key = f"{prefix}/param/{args.param}"

    if args.check_errors:
        session.put(key, "not-a-number")
        reason = json.loads(errors.get(timeout=args.timeout))
        print(f"rejected as expected: {reason['reason']}", flush=True)

    last_put = None  # (value, put time, raised): the put waiting to show in a frame
    latencies = []
    by_direction = {"raise": [], "lower": []}
    previous = center
    seen = skipped = k = 0
    while seen < args.frames:
        try:
            item = frames.get(timeout=args.timeout)
        except queue.Empty:
            print(f"error: no frame within {args.timeout} s", file=sys.stderr)
            return 1
        # Keep up with the server: read every waiting frame's attachment (the first frame
        # with the put's value ends its latency), decode only the newest frame.
        items = [item]
        while not frames.empty():
            items.append(frames.get())
        skipped += len(items) - 1
        reflected_at = None
        if last_put is not None:
            for t_recv, _, _, attachment in items:
                value = json.loads(attachment).get("params", {}).get(args.param)
                if t_recv >= last_put[1] and value is not None and abs(value - last_put[0]) <= 1e-12:
                    reflected_at = t_recv
                    break
        seen += 1
        t_recv, payload, encoding, attachment = items[-1]
        # While a put waits to show, the columns are not read: in Python that takes
        # milliseconds, during which the arrival of the next frame could not be timed.
        waiting = last_put is not None and reflected_at is None
        pc, n, cols = decode(payload, columns=not waiting)
        meta = json.loads(attachment)
        value = meta.get("params", {}).get(args.param)
        ranges = ""
        if cols:
            p, nd = cols["pressure"], cols["number_density"]
            ranges = (f" p=[{min(p):.1f}, {max(p):.1f}] mean {sum(p) / n:.1f} Pa "
                      f"n=[{min(nd):.3f}, {max(nd):.3f}]")
        print(
            f"frame step={meta.get('step')} t={pc.timestamp.seconds + pc.timestamp.nanos * 1e-9:.4f} "
            f"particles={n} encoding={encoding}{ranges} {args.param}={value}",
            flush=True,
        )
        if waiting:
            continue  # not yet: wait for the next frame
        if last_put is not None:
            v, t_put, raised = last_put
            latencies.append(reflected_at - t_put)
            by_direction["raise" if raised else "lower"].append(reflected_at - t_put)
            print(f"reflected {args.param}={v} after {1e3 * (reflected_at - t_put):.2f} ms", flush=True)
            previous = v
        # The previous value shows in the frames: move the wall on.
        k += 1
        v = round(center + args.amplitude * (1 - math.cos(2 * math.pi * k / args.period)) / 2, 9)
        last_put = (v, time.monotonic(), v > previous)
        session.put(key, repr(v))

    while not errors.empty():
        print(f"error key: {errors.get()}", flush=True)
    summary = {
        "frames": seen,
        "skipped": skipped,
        "puts": k,
        "reflected": len(latencies),
        "latency_ms_mean": 1e3 * sum(latencies) / len(latencies) if latencies else None,
        "latency_ms_median": median_ms(latencies),
        "latency_ms_max": 1e3 * max(latencies) if latencies else None,
        "latency_ms_median_raise": median_ms(by_direction["raise"]),
        "latency_ms_median_lower": median_ms(by_direction["lower"]),
        "last_stats_step": stats.get("step"),
        "recomputes": stats.get("wall_updates", {}).get("recomputes"),
        # The server's own figure, from the put's arrival to its frame's publication.
        "server_put_to_frame": stats.get("put_to_frame"),
    }
    print(f"summary: {json.dumps(summary)}", flush=True)
    for s in (sub_frames, sub_errors, sub_stats):
        s.undeclare()
    session.close()
    return 0 if seen >= args.frames and latencies else 1


if __name__ == "__main__":
    sys.exit(main())
