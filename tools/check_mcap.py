#!/usr/bin/env python3
"""Read an imps MCAP log with clients this project did not write and print what it holds.

Uses the `mcap` package (CRC checks on), Foxglove's protobuf schemas
(`foxglove-schemas-protobuf`) to decode every `foxglove.PointCloud` and
`foxglove.SceneUpdate`, and `jsonschema` to validate every JSON message against the JSON
Schema its channel names. Prints one JSON object (tests/mcap.rs asserts on it):

  {"profile", "library", "topics": {topic: {"schema", "schema_encoding",
   "message_encoding", "count"}}, "metadata": {name: {...}}, "attachments": [{"name",
   "media_type", "size"}], "frames": [{"log_time", "points", "fields", "stride", "step"}],
   "last_frame": {field: [values]}, "walls": [{"log_time", "lines", "line_points",
   "triangles"}], "stats_steps": [..], "errors": [..], "summary": {...}}

Exits non-zero (with the reason on stderr) if anything fails to decode or validate.

Usage: tools/check_mcap.py FILE.mcap
"""
import json
import struct
import sys

import jsonschema
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.reader import make_reader

FLOAT64 = 8


def point_columns(pc):
    """The point cloud's columns by field name (every field FLOAT64)."""
    n = len(pc.data) // pc.point_stride
    cols = {}
    for f in pc.fields:
        if f.type != FLOAT64:
            raise ValueError(f"field {f.name} is not FLOAT64")
        cols[f.name] = [
            struct.unpack_from("<d", pc.data, i * pc.point_stride + f.offset)[0]
            for i in range(n)
        ]
    return cols


def main(path):
    out = {"topics": {}, "frames": [], "walls": [], "stats_steps": [], "errors": []}
    validators = {}
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        header = reader.get_header()
        out["profile"], out["library"] = header.profile, header.library
        attachments_by_frame = {}
        last = None
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            t = out["topics"].setdefault(
                channel.topic,
                {
                    "schema": schema.name,
                    "schema_encoding": schema.encoding,
                    "message_encoding": channel.message_encoding,
                    "count": 0,
                },
            )
            t["count"] += 1
            if schema.encoding == "protobuf" and schema.name == "foxglove.PointCloud":
                pc = PointCloud()
                pc.ParseFromString(message.data)
                cols = point_columns(pc)
                stamp = pc.timestamp.seconds * 10**9 + pc.timestamp.nanos
                if stamp != message.log_time:
                    raise ValueError(f"frame stamp {stamp} != log time {message.log_time}")
                out["frames"].append(
                    {
                        "log_time": message.log_time,
                        "points": len(pc.data) // pc.point_stride,
                        "fields": [fl.name for fl in pc.fields],
                        "stride": pc.point_stride,
                    }
                )
                last = cols
            elif schema.encoding == "protobuf" and schema.name == "foxglove.SceneUpdate":
                su = SceneUpdate()
                su.ParseFromString(message.data)
                (e,) = su.entities
                out["walls"].append(
                    {
                        "log_time": message.log_time,
                        "id": e.id,
                        "lines": len(e.lines),
                        "line_points": sum(len(l.points) for l in e.lines),
                        "triangles": sum(len(tr.indices) // 3 for tr in e.triangles),
                    }
                )
            elif schema.encoding == "jsonschema":
                if message.data and channel.message_encoding != "json":
                    raise ValueError(f"{channel.topic}: encoding {channel.message_encoding}")
                v = validators.get(schema.id)
                if v is None:
                    v = jsonschema.Draft202012Validator(json.loads(schema.data))
                    validators[schema.id] = v
                doc = json.loads(message.data)
                v.validate(doc)
                suffix = channel.topic.rsplit("/", 1)[-1]
                if suffix == "stats":
                    out["stats_steps"].append(doc["step"])
                elif suffix == "frame_attachment":
                    attachments_by_frame[message.log_time] = doc
                elif suffix == "error":
                    out["errors"].append(doc)
                elif suffix == "summary":
                    out["summary"] = doc
            else:
                raise ValueError(f"{channel.topic}: unexpected schema {schema.name}")
        for fr in out["frames"]:
            att = attachments_by_frame.get(fr["log_time"])
            fr["step"] = att["step"] if att else None
        out["last_frame"] = last
        out["metadata"] = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        out["attachments"] = [
            {"name": a.name, "media_type": a.media_type, "size": len(a.data),
             "text": a.data.decode() if a.media_type.startswith("application/toml") else None}
            for a in reader.iter_attachments()
        ]
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            raise ValueError("no summary section (the file was not finished)")
        out["message_count"] = summary.statistics.message_count
        out["chunks"] = summary.statistics.chunk_count
        out["compression"] = sorted({c.compression for c in summary.chunk_indexes})
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    try:
        main(sys.argv[1])
    except Exception as e:  # the reason, for the test's message
        sys.exit(f"check_mcap: {type(e).__name__}: {e}")
