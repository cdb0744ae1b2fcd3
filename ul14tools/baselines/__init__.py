"""Methods that need no training: trivial floors (center, random) and classical matchers
(normalised cross-correlation, SIFT with RANSAC), all behind ``ul14 predict --method``.

Predictors are registered by name, as timm registers models; ``ul14 predict --method NAME`` and
the demo run every registered one::

    from ul14tools.baselines import register_predictor

    @register_predictor("corner", "the top-left pixel of every view")
    def corner(query, *, seed, fov_deg):
        return [(view.name, 0.0, 0.0, False) for view in query.views]

A predictor maps one query to ``[(view name, row, col, fell_back)]`` in the UL14 pixel-index
convention; ``fell_back`` says that it used its fallback (SIFT's NCC) for that view. It must be a
module-level function: ``--workers`` sends it to other processes by name.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable


@dataclass(frozen=True)
class Predictor:
    name: str
    summary: str  # one line, shown by ``ul14 predict --help``
    predict_query: Callable  # (query, *, seed, fov_deg) -> [(view name, row, col, fell_back)]


_PREDICTORS: dict[str, Predictor] = {}


def register_predictor(name: str, summary: str):
    """Decorator: register a predictor under ``name`` (a name is registered once)."""
    def register(predict_query: Callable) -> Callable:
        if name in _PREDICTORS:
            raise ValueError(f"a predictor named {name!r} is registered already")
        _PREDICTORS[name] = Predictor(name, summary, predict_query)
        return predict_query
    return register


def _load_builtins() -> None:
    # Imported on first use, not with the package: it brings OpenCV, which listing needs not.
    from . import predict  # noqa: F401  (registers center, random, ncc and sift)


def list_predictors() -> tuple[str, ...]:
    """The registered predictors' names: the built-in ones first, in registration order."""
    _load_builtins()
    return tuple(_PREDICTORS)


def get_predictor(name: str) -> Predictor:
    _load_builtins()
    try:
        return _PREDICTORS[name]
    except KeyError:
        raise ValueError(f"unknown method {name!r}; choose from {', '.join(_PREDICTORS)}") from None
