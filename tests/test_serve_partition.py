"""The public/private partition of ``ul14 serve`` (ul14tools/serve/partition.py): by query,
seeded, disjoint and covering."""
from __future__ import annotations

import numpy as np
import pytest

from ul14tools.serve.partition import digest, partition

NAMES = [f"q{i:03d}" for i in range(40)]


def test_the_same_seed_gives_the_same_partition_whatever_the_order_of_the_names():
    first = partition(NAMES, 7)
    again = partition(list(reversed(NAMES)) + NAMES[:5], 7)  # order and repeats do not matter
    assert first == again and digest(first) == digest(again)


def test_the_parts_are_disjoint_cover_the_queries_and_hold_the_fraction():
    for fraction, public in ((0.5, 20), (0.3, 12), (0.25, 10), (0.01, 1), (0.99, 39)):
        p = partition(NAMES, 3, fraction)
        assert not p.public & p.private and p.public | p.private == set(NAMES)
        assert len(p.public) == public, fraction


def test_the_rule_is_the_documented_one():
    """Sorted names, indices drawn by numpy's default_rng(seed).choice without replacement."""
    names = sorted(NAMES)
    chosen = np.random.default_rng(11).choice(len(names), 20, replace=False)
    assert partition(reversed(NAMES), 11).public == {names[i] for i in chosen}


def test_another_seed_gives_another_partition():
    drawn = {digest(partition(NAMES, seed)) for seed in range(20)}
    assert len(drawn) == 20
    assert partition(NAMES, 1).public != partition(NAMES, 2).public


def test_too_few_queries_or_a_bad_fraction_are_refused_in_one_line():
    with pytest.raises(ValueError, match="needs at least 2"):
        partition(["only"], 0)
    for bad in (0, 1, 1.5, -0.1):
        with pytest.raises(ValueError, match="must be above 0 and below 1"):
            partition(NAMES, 0, bad)
    two = partition(["a", "b"], 0, 0.9)  # neither part is ever empty
    assert len(two.public) == len(two.private) == 1
