"""UAV flight logs in MCAP: camera frames and GNSS fixes, in Foxglove's JSON-encoded schemas.

Frames are ``foxglove.CompressedImage`` messages and fixes ``foxglove.LocationFix`` messages,
on any topics; a frame's position is interpolated linearly in time between the two fixes around
it, as frames and fixes are rarely stamped at the same instant.
"""
from __future__ import annotations

import base64
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.writer import Writer

from ..atomic import atomic_path

IMAGE_SCHEMA = "foxglove.CompressedImage"
FIX_SCHEMA = "foxglove.LocationFix"
_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_SCHEMAS = {
    IMAGE_SCHEMA: {
        "title": IMAGE_SCHEMA, "type": "object",
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"},
                       "data": {"type": "string", "contentEncoding": "base64"},
                       "format": {"type": "string"}},
    },
    FIX_SCHEMA: {
        "title": FIX_SCHEMA, "type": "object",
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"},
                       "latitude": {"type": "number"}, "longitude": {"type": "number"},
                       "altitude": {"type": "number"},
                       "position_covariance": {"type": "array", "items": {"type": "number"}},
                       "position_covariance_type": {"type": "integer"}},
    },
}


@dataclass(frozen=True)
class Frame:
    time_ns: int
    jpeg: bytes
    lat: float
    lon: float
    altitude_m: float


def _stamp(t_ns: int) -> dict:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def write_flight(path: Path, frames: list[tuple[int, bytes]],
                 fixes: list[tuple[int, float, float, float]],
                 image_topic: str = "/uav/camera/image", fix_topic: str = "/uav/gnss") -> None:
    """``frames``: (time ns, JPEG bytes); ``fixes``: (time ns, lat, lon, altitude m)."""
    with atomic_path(path) as tmp, open(tmp, "wb") as stream:
        writer = Writer(stream)
        writer.start(profile="", library="ul14tools")
        ids = {name: writer.register_schema(name, "jsonschema", json.dumps(s).encode())
               for name, s in _SCHEMAS.items()}
        image_ch = writer.register_channel(image_topic, "json", ids[IMAGE_SCHEMA])
        fix_ch = writer.register_channel(fix_topic, "json", ids[FIX_SCHEMA])
        events = [(t, 0, i) for i, (t, _) in enumerate(frames)] + \
                 [(t, 1, i) for i, (t, *_) in enumerate(fixes)]
        for t, kind, i in sorted(events):
            if kind == 0:
                msg = {"timestamp": _stamp(t), "frame_id": "uav_camera",
                       "data": base64.b64encode(frames[i][1]).decode("ascii"), "format": "jpeg"}
                writer.add_message(image_ch, t, json.dumps(msg).encode(), t)
            else:
                _, lat, lon, alt = fixes[i]
                msg = {"timestamp": _stamp(t), "frame_id": "uav", "latitude": lat,
                       "longitude": lon, "altitude": alt, "position_covariance": [0.0] * 9,
                       "position_covariance_type": 0}
                writer.add_message(fix_ch, t, json.dumps(msg).encode(), t)
        writer.finish()


def _time(msg: dict, fallback: int) -> int:
    ts = msg.get("timestamp")
    if isinstance(ts, dict) and "sec" in ts:
        return int(ts["sec"]) * 1_000_000_000 + int(ts.get("nsec", 0))
    return fallback


def read_flight(path: Path, problems: list[str]) -> list[Frame]:
    """Every camera frame with its interpolated position; problems are appended per frame."""
    images, fixes = [], []
    try:
        with open(path, "rb") as stream:
            for schema, channel, message in make_reader(stream).iter_messages():
                name = schema.name if schema is not None else ""
                if name not in _SCHEMAS:
                    continue
                if channel.message_encoding != "json":
                    problems.append(f"{path}: topic {channel.topic}: {channel.message_encoding} "
                                    "encoding is not supported; write JSON-encoded messages")
                    continue
                msg = json.loads(message.data)
                t = _time(msg, message.log_time)
                if name == IMAGE_SCHEMA:
                    images.append((t, msg))
                else:
                    fixes.append((t, float(msg["latitude"]), float(msg["longitude"]),
                                  float(msg.get("altitude", 0.0))))
    except (OSError, ValueError, KeyError) as exc:
        problems.append(f"{path}: unreadable flight log: {exc}")
        return []
    if not fixes:
        if images:
            problems.append(f"{path}: {len(images)} frame(s) but no {FIX_SCHEMA} messages")
        return []
    fixes.sort()
    ft = np.array([f[0] for f in fixes], dtype=np.int64)
    table = np.array([f[1:] for f in fixes])
    frames = []
    for t, msg in sorted(images, key=lambda item: item[0]):
        if not ft[0] <= t <= ft[-1]:
            problems.append(f"{path}: frame at t={t} ns lies outside the GNSS fixes "
                            f"({ft[0]}..{ft[-1]} ns); skipped")
            continue
        lat, lon, alt = (float(np.interp(t, ft, table[:, k])) for k in range(3))
        try:
            jpeg = base64.b64decode(msg["data"], validate=True)
        except (KeyError, ValueError):
            problems.append(f"{path}: frame at t={t} ns has no base64 image data; skipped")
            continue
        frames.append(Frame(t, jpeg, lat, lon, alt))
    return frames
