"""``ul14 predict --method``: run a training-free method over a split and write a submission."""
from __future__ import annotations

import json
import multiprocessing as mp
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from .. import atomic, geo, jsonread
from ..layout import Query, TestSplit, read_finished_split
from ..outputs import Output, check_outputs
from ..scoring.submission import write_predictions_csv
from . import get_predictor, list_predictors, register_predictor
from .matching import NccMatcher, SiftMatcher
from .trivial import center_of, random_in


@dataclass
class PredictResult:
    path: Path
    method: str
    pairs: int
    fallbacks: int
    seconds: float

    @property
    def fallback_share(self) -> float:
        return self.fallbacks / self.pairs if self.pairs else 0.0


def view_m_per_px(view) -> float:
    """Mean metres per pixel of a view, from its corners (haversine, UL14 radius)."""
    c = view.corners
    ns, ew = geo.view_side_lengths_m(c.tl_lat, c.tl_lon, c.br_lat, c.br_lon)
    return float((ns / view.height + ew / view.width) / 2)


@register_predictor("center", "the centre of every view (a floor: reads no pixels)")
def predict_center(query: Query, *, seed: int, fov_deg: float):
    return [(v.name, *center_of(v.height, v.width), False) for v in query.views]


@register_predictor("random", "a uniform random position per view, drawn from --seed (a floor)")
def predict_random(query: Query, *, seed: int, fov_deg: float):
    return [(v.name, *random_in(v.height, v.width, seed, query.name, v.name), False) for v in query.views]


@register_predictor("ncc", "normalised cross-correlation of the UAV photo at its footprint scale")
def predict_ncc(query: Query, *, seed: int, fov_deg: float):
    return _match_views(query, NccMatcher(fov_deg=fov_deg))


@register_predictor("sift", "SIFT matches with RANSAC, NCC where too few match")
def predict_sift(query: Query, *, seed: int, fov_deg: float):
    return _match_views(query, SiftMatcher(fov_deg=fov_deg, fallback=NccMatcher(fov_deg=fov_deg)))


#: the built-in predictors (``demo`` runs them all); ``list_predictors()`` adds any registered later
METHODS = list_predictors()


def _match_views(query: Query, matcher):
    """[(view name, row, col, fallback)] of a matcher over one query's views."""
    uav = cv2.imread(str(query.uav_path), cv2.IMREAD_GRAYSCALE)
    if uav is None:
        raise OSError(f"{query.uav_path}: cannot decode the UAV image")
    out = []
    for v in query.views:
        view = cv2.imread(str(v.path), cv2.IMREAD_GRAYSCALE)
        if view is None:
            raise OSError(f"{v.path}: cannot decode the satellite view")
        p = matcher.predict(uav, view, view_m_per_px(v), float(query.uav_height))
        row = float(np.clip(p.row, -0.5, v.height - 0.5))
        col = float(np.clip(p.col, -0.5, v.width - 0.5))
        out.append((v.name, row, col, p.fallback))
    return out


def _predict_many(queries, predict_query, seed, fov_deg):
    return [(q.name, predict_query(q, seed=seed, fov_deg=fov_deg)) for q in queries]


def _is_meta(path: Path) -> bool:
    """A side file this function wrote (it goes with its CSV, which is checked on its own)."""
    try:
        data = jsonread.read(path)
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and {"method", "pairs", "fallbacks"} <= data.keys()


def predict_split(split: TestSplit | str | Path, method: str, out: str | Path, workers: int = 1,
                  seed: int = 0, fov_deg: float = 60.0, show_progress: bool = True,
                  overwrite: bool = False, data_name: str | None = None) -> PredictResult:
    """Predict every view of a split with ``method`` and write ``out`` (CSV, atomically) and
    ``out`` + ``.meta.json`` (method, options, fallback count, time, and the split as ``data``:
    ``data_name``, default the split's folder as given). A caller writing into a folder that is
    renamed into place afterwards (``ul14 demo``) names the split as it will be found then."""
    predict_query = get_predictor(method).predict_query
    out = Path(out)
    meta_path = out.with_name(out.name + ".meta.json")
    root = split.root if isinstance(split, TestSplit) else split
    check_outputs([out], inputs=[root], overwrite=overwrite)
    # its side file only once the CSV itself may be written: one line per refusal
    check_outputs([Output(meta_path, "--out (.meta.json)", ours=_is_meta)], inputs=[root],
                  overwrite=overwrite)
    if not isinstance(split, TestSplit):
        split = read_finished_split(split)
    start = time.perf_counter()
    queries = list(split.queries)
    results: dict[str, list] = {}
    bar = tqdm(total=len(queries), unit="query", desc=f"predict {method}", disable=not show_progress)
    if workers <= 1:
        for q in queries:
            results[q.name] = predict_query(q, seed=seed, fov_deg=fov_deg)
            bar.update()
    else:
        chunks = [queries[i::workers * 4] for i in range(workers * 4)]
        ctx = mp.get_context("spawn")
        with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
            futures = [pool.submit(_predict_many, c, predict_query, seed, fov_deg) for c in chunks if c]
            for f in futures:
                for name, rows in f.result():
                    results[name] = rows
                    bar.update()
    bar.close()
    rows = [(q.name, name, row, col) for q in queries for name, row, col, _ in results[q.name]]
    fallbacks = sum(fell_back for q in queries for *_, fell_back in results[q.name])
    write_predictions_csv(out, rows)
    result = PredictResult(out, method, len(rows), fallbacks, time.perf_counter() - start)
    meta = {"method": method, "seed": seed, "fov_deg": fov_deg, "pairs": result.pairs,
            "fallbacks": fallbacks, "fallback_share": result.fallback_share,
            "seconds": result.seconds, "workers": workers, "data": data_name or str(split.root),
            "fingerprint": split.fingerprint()}
    atomic.write_text(meta_path, json.dumps(meta, indent=2) + "\n")
    return result
