"""What the budget's builds reuse from each other (geometry.split's cache) gives the mesh a build
from scratch gives: contact pairs of changed triangles, segments of unchanged shapes, triangles'
cuts (renumbered where the vertex and triangle ids moved). Oracles: brute-force box overlaps, and
the same call without the cache."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from radiosity_cl.geometry import split


def _floor(n, size=1.0):
    xs = np.linspace(-size, size, n + 1)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    V = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    idx = np.arange(len(V)).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return V, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def _wall(p0, p1, zlo, zhi):
    V = np.array([[*p0, zlo], [*p1, zlo], [*p1, zhi], [*p0, zhi]], float)
    return V, np.array([[0, 1, 2], [0, 2, 3]])


def _scene(spacer_tris, floor_groups):
    """A far-away spacer of *spacer_tris* triangles first (it shifts every id after it; the scene
    box, so the tolerance, stays the same), a floor
    of 8 x 8 quads (one element per *floor_groups* x 1 block of triangles), a wall piercing it
    on a slant and a box standing on it."""
    parts = [
        (
            np.array([[50.0, 50, 50], [51, 50, 50], [50, 51, 50], [51, 51, 50]])[: 2 + spacer_tris],
            np.array([[0, 1, 2], [1, 3, 2]])[:spacer_tris],
        )
    ]
    parts.append(_floor(8))
    parts.append(_wall((-0.83, -0.91), (0.77, 0.64), -0.4, 0.6))
    box = [
        _wall(p, q, 0.0, 0.3)
        for p, q in (
            ((0.1, 0.1), (0.55, 0.1)),
            ((0.55, 0.1), (0.55, 0.5)),
            ((0.55, 0.5), (0.1, 0.5)),
            ((0.1, 0.5), (0.1, 0.1)),
        )
    ]
    Vb = np.concatenate([v for v, _ in box])
    Tb = np.concatenate([t + 4 * i for i, (_, t) in enumerate(box)])
    parts.append((Vb, Tb))
    V, T, shape, el = [], [], [], []
    nv = ne = 0
    for si, (v, t) in enumerate(parts):
        V.append(v)
        T.append(t + nv)
        shape.append(np.full(len(t), si))
        e = np.arange(len(t)) // (floor_groups if si == 1 else 1) + ne
        el.append(e)
        nv += len(v)
        ne = int(e.max()) + 1
    return np.concatenate(V), np.concatenate(T), np.concatenate(shape), np.concatenate(el), ne


def _same(r1, r0):
    for f in dataclasses.fields(r1):
        a, b = getattr(r1, f.name), getattr(r0, f.name)
        if f.name == "stats":
            drop = ("seconds", "triangles_cut_reused")
            a = {k: v for k, v in a.items() if not k.startswith(drop)}
            b = {k: v for k, v in b.items() if not k.startswith(drop)}
            assert a == b
        else:
            assert np.array_equal(a, b), f.name


@pytest.mark.parametrize("min_length", [0.0, 0.3])
@pytest.mark.parametrize("groups", [1, 4])
def test_second_cut_with_the_cache_equals_a_cut_without(groups, min_length):
    """The second of two cuts (the spacer re-meshed with another triangle count, so that every
    vertex and triangle id moves, and the floor's elements grouped otherwise, which changes
    which short contacts are ignored with *min_length*) reuses the first one's segments and
    cuts, and gives exactly the result of the same cut without the cache."""
    cache = {}
    V, T, shape, el, n = _scene(1, 2)
    first = split.split_contacts(V, T, shape, el, n, cache=cache, min_length=min_length)
    assert first is not None and first.stats["triangles_cut"] > 0
    V, T, shape, el, n = _scene(2, groups)
    again = split.split_contacts(V, T, shape, el, n, cache=cache, min_length=min_length)
    fresh = split.split_contacts(V, T, shape, el, n, min_length=min_length)
    assert again.stats["triangles_cut_reused"] > 0 and fresh.stats["triangles_cut_reused"] == 0
    _same(again, fresh)


@pytest.mark.parametrize("limit", [None, 0])
@pytest.mark.parametrize("seed", range(3))
def test_changed_pairs_match_brute_force(seed, limit, monkeypatch):
    """The pairs with a changed triangle, by direct tests (few changed triangles) and by the
    descent (beyond BRUTE_PAIR_TESTS), are exactly the brute-force overlapping pairs of
    different ids with at least one changed triangle, each once."""
    if limit is not None:
        monkeypatch.setattr(split, "BRUTE_PAIR_TESTS", limit)
    rng = np.random.default_rng(seed)
    n = 900
    c = rng.uniform(-10, 10, (n, 3))
    size = np.exp(rng.uniform(np.log(0.01), np.log(8), (n, 3)))
    size[rng.random(n) < 0.3, rng.integers(0, 3)] = 0.0  # flat boxes
    lo, hi = c - size / 2, c + size / 2
    lo[:5], hi[:5] = lo[5:10], hi[5:10]  # boxes that touch exactly
    changed = rng.random(n) < 0.05
    sid = np.where(changed, rng.integers(0, 4, n), 4)
    a, b = split._changed_pairs(lo, hi, sid, changed)
    ov = ((lo[:, None] <= hi[None]) & (lo[None] <= hi[:, None])).all(2) & (sid[:, None] != sid[None])
    ov &= changed[:, None] | changed[None]
    i, j = np.nonzero(np.triu(ov, 1))
    got = list(zip(a.tolist(), b.tolist()))
    assert len(got) == len(set(got))
    assert set(got) == set(zip(i.tolist(), j.tolist()))
