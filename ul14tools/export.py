"""``ul14 export mcap``: replay a localisation run in an MCAP viewer such as Foxglove.

One second per query, in order of place, height and index: the UAV frame on
``/uav/camera/image``, the true position on ``/groundtruth/fix`` and the predicted position of
each satellite view on ``/prediction/<view>`` (e.g. ``/prediction/0`` for the smallest scale).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .atomic import atomic_path
from .layout import read_test_split
from .outputs import check_outputs
from .scoring.api import score
from .scoring.truth import GroundTruth
from .sources.flightlog import JsonMcapWriter

START_NS = 1_700_000_000_000_000_000
STEP_NS = 1_000_000_000


def export_mcap(data, pred, out, protocol: str = "ul14", allow_missing: bool = False,
                overwrite: bool = False) -> Path:
    """Write the replay; a submission that lacks pairs is refused unless ``allow_missing``
    (as in ``ul14 score``), so that a replay never silently shows part of a run."""
    check_outputs([out], inputs=[data, pred], overwrite=overwrite)
    split = read_test_split(data)
    truth = GroundTruth.from_split(split)
    results, _ = score(truth, pred, protocol=protocol, allow_missing=allow_missing)
    with atomic_path(out) as tmp, open(tmp, "wb") as stream:
        writer = JsonMcapWriter(stream)
        for i, q in enumerate(split.queries):
            t = START_NS + i * STEP_NS
            writer.image("/uav/camera/image", t, q.uav_path.read_bytes())
            writer.fix("/groundtruth/fix", t, q.lat, q.lon, float(q.uav_height), frame_id=q.name)
            for v in q.views:
                j = truth.index[(q.name, v.name)]
                if results.covered[j] and np.isfinite(results.pred_lat[j]):
                    writer.fix(f"/prediction/{Path(v.name).stem}", t, float(results.pred_lat[j]),
                               float(results.pred_lon[j]), float(q.uav_height), frame_id=q.name)
        writer.finish()
    return Path(out)
