"""The public/private partition of a phase's test queries (by query, never by pair: the views of
one query are alike, so splitting them would let the public part tell about the private one).

The rule, fixed so that anyone holding the split and the seed can recompute it: take the query
names in Python's sorted order; the public part has ``floor(fraction * n + 0.5)`` of them
(computed in floating point, as written),
clamped to 1 .. n - 1 so that neither part is empty; they are the names at the indices
``numpy.random.default_rng(seed).choice(n, n_public, replace=False)``; the other queries are the
private part. :func:`digest` names a partition, recorded at init so that a worker whose numpy
drew another one refuses to score rather than silently change the parts."""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numpy as np

DEFAULT_PUBLIC_FRACTION = 0.5
PARTS = ("public", "private")


@dataclass(frozen=True)
class Partition:
    public: frozenset[str]
    private: frozenset[str]

    def part(self, name: str) -> frozenset[str]:
        return {"public": self.public, "private": self.private}[name]


def partition(query_names, seed: int, fraction: float = DEFAULT_PUBLIC_FRACTION) -> Partition:
    names = sorted(set(query_names))
    if len(names) < 2:
        raise ValueError(f"the split has {len(names)} query; a public/private partition needs at least 2")
    if not 0 < fraction < 1:
        raise ValueError(f"the public fraction {fraction!r} must be above 0 and below 1")
    n_public = min(max(math.floor(fraction * len(names) + 0.5), 1), len(names) - 1)
    chosen = np.random.default_rng(seed).choice(len(names), n_public, replace=False)
    public = frozenset(names[i] for i in chosen)
    return Partition(public, frozenset(names) - public)


def digest(p: Partition) -> str:
    """sha256 of the sorted public names, one a line: equal digests, equal partitions."""
    return hashlib.sha256("".join(f"{n}\n" for n in sorted(p.public)).encode("utf-8")).hexdigest()
