"""Packing robots on hosts: at most ``pack`` per host, every role spread evenly."""
from __future__ import annotations

from collections import Counter

import pytest

from world.config import assign_hosts, resolve


def _robots(workers: int, guides: int) -> list[dict]:
    return [{"id": i, "role": "worker" if i < workers else "guide"} for i in range(workers + guides)]


@pytest.mark.parametrize("workers,guides,pack", [(300, 16, 79), (50, 4, 14), (50, 9, 30), (7, 1, 3)])
def test_every_host_gets_its_share_of_each_role(workers, guides, pack):
    hosts = assign_hosts(_robots(workers, guides), pack)
    n = workers + guides
    assert len(hosts) == -(-n // pack)
    placed = [i for h in hosts for i in h["robots"]]
    assert sorted(placed) == list(range(n))
    assert max(len(h["robots"]) for h in hosts) <= pack
    per_host = [Counter("guide" if i >= workers else "worker" for i in h["robots"]) for h in hosts]
    for role in ("worker", "guide"):
        counts = [c[role] for c in per_host]
        assert max(counts) - min(counts) <= 1, (role, counts)
    assert all(h["robots"] == sorted(h["robots"]) for h in hosts)


def test_one_robot_per_host_keeps_id_order():
    hosts = assign_hosts(_robots(5, 2), 1)
    assert [h["robots"] for h in hosts] == [[i] for i in range(7)]
    assert [h["name"] for h in hosts] == [f"h{i}" for i in range(7)]


def test_resolve_packs_guides_across_hosts():
    robots = [{"id": i, "role": "worker" if i < 12 else "guide", "script": "x:Y", "x": float(i),
               "y": 0.0, "theta": 0.0} for i in range(16)]
    cfg = resolve({"robots": robots}, pack=4)
    assert [sum(1 for i in h["robots"] if i >= 12) for h in cfg["hosts"]] == [1, 1, 1, 1]
