"""The per-pair table behind every score: one row per (query, satellite view).

``ul14 score --pairs`` writes it and ``ul14 compare`` is computed from it, so that users can
run their own analysis on exactly the numbers the tables summarise.
"""
from __future__ import annotations

import csv
import io
from dataclasses import dataclass

import numpy as np

from .evaluate import PairResults
from .protocol import threshold_key

PAIR_COLUMNS = ("query", "satellite", "map_size", "place", "height", "error_m", "rds")


@dataclass(frozen=True)
class PairTable:
    """Column arrays, in the canonical pair order of the ground truth."""

    query: np.ndarray  # object: query folder names
    satellite: np.ndarray  # object: view file names
    map_size: np.ndarray  # float: the view's map size as the data set records it
    place: np.ndarray  # object
    height: np.ndarray  # int: UAV height in metres
    error_m: np.ndarray  # float: inf where the pair was not predicted
    rds: np.ndarray  # float: 0 where the pair was not predicted

    def __len__(self) -> int:
        return len(self.query)

    def rows(self):
        """(query, satellite, map_size, place, height, error_m, rds) tuples."""
        return zip(self.query.tolist(), self.satellite.tolist(), self.map_size.tolist(),
                   self.place.tolist(), self.height.tolist(), self.error_m.tolist(),
                   self.rds.tolist())


def pair_table(results: PairResults) -> PairTable:
    truth = results.truth
    return PairTable(
        query=np.array([q for q, _ in truth.keys], dtype=object),
        satellite=np.array([s for _, s in truth.keys], dtype=object),
        map_size=truth.map_size.copy(), place=truth.place.copy(),
        height=truth.uav_height.copy(), error_m=results.error_m.copy(), rds=results.rds.copy())


def to_pairs_csv(table: PairTable) -> str:
    """CSV with the columns of :data:`PAIR_COLUMNS`; floats written exactly (repr), a pair
    without prediction has ``error_m`` ``inf`` and ``rds`` 0."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(PAIR_COLUMNS)
    for q, s, m, p, h, e, r in table.rows():
        writer.writerow([q, s, threshold_key(m), p, h, repr(e), repr(r)])
    return out.getvalue()
