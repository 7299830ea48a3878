"""Helpers that replace numpy reductions for speed in the meshing and the element lookup must
give numpy's results bit for bit (the meshes, tables and images stay the same): against numpy's
own ``np.unique`` and ``(x * y).sum(1)``, on values that include signed zeros, infinities and
repeats."""

from __future__ import annotations

import numpy as np
import pytest

from radiosity_cl.geometry import element_lookup, elements
from radiosity_cl.geometry.elements import unique_ints

SPECIAL = np.array([0.0, -0.0, 1.0, -1.0, 1e-300, -1e-300, 2.5, -3.75, np.inf, -np.inf])


def test_dot3_is_numpys_row_sum_bit_for_bit():
    rng = np.random.default_rng(3)
    for x, y in [
        (rng.choice(SPECIAL, (20000, 3)), rng.choice(SPECIAL, (20000, 3))),
        (rng.standard_normal((5000, 3)), rng.standard_normal((5000, 3))),
    ]:
        with np.errstate(invalid="ignore"):
            want = (x * y).sum(1)
            got = element_lookup._dot3(x, y)
        nan = np.isnan(want)
        assert (np.isnan(got) == nan).all()
        assert got[~nan].tobytes() == want[~nan].tobytes()  # signed zeros included
    assert (
        np.signbit(element_lookup._dot3(np.full((1, 3), -0.0), np.ones((1, 3))))[0]
        == np.signbit((np.full((1, 3), -0.0) * np.ones((1, 3))).sum(1))[0]
    )


def test_bary_map_rows_are_the_stacked_maps():
    rng = np.random.default_rng(4)
    tv = rng.choice(SPECIAL[:8], (3000, 3, 3))
    tv[:1000] = rng.standard_normal((1000, 3, 3))
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        a, q1, q2, ok = element_lookup._bary_map_rows(tv)
        a_, q, ok_ = element_lookup._bary_maps(tv)
    e1, e2 = tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0]
    d01 = (e1 * e2).sum(1)  # numpy's reduction, the one _dot3 stands for
    assert element_lookup._dot3(e1, e2)[np.isfinite(d01)].tobytes() == d01[np.isfinite(d01)].tobytes()
    assert (ok == ok_).all() and q[:, 0].tobytes() == q1.tobytes() and q[:, 1].tobytes() == q2.tobytes()


@pytest.mark.parametrize(
    "a",
    [
        np.zeros(0, np.int64),
        np.array([3, 1, 3, -2, 7, 7, 7]),
        np.random.default_rng(5).integers(-50, 50, (400, 3)),
        np.random.default_rng(6).integers(0, 2**40, 100000),
        np.array([[5]], np.int32),
    ],
)
def test_unique_ints_is_np_unique(a):
    got, want = unique_ints(a), np.unique(a)
    assert got.dtype == want.dtype and got.shape == want.shape and got.tobytes() == want.tobytes()


def _specials(shape, seed):
    rng = np.random.default_rng(seed)
    x = rng.choice(SPECIAL[:8], shape)  # finite: zeros of both signs, tiny, ordinary
    x.reshape(-1)[: x.size // 2] = rng.standard_normal(x.size // 2)
    return x


def test_corner_mean_is_numpys_mean_bit_for_bit():
    p = _specials((30000, 3, 3), 7)
    assert elements._corner_mean(p).tobytes() == p.mean(1).tobytes()
    assert (
        np.signbit(elements._corner_mean(np.full((1, 3, 1), -0.0)))[0, 0]
        == np.signbit(np.full((1, 3, 1), -0.0).mean(1))[0, 0]
    )


def test_norm_rows_and_column_extremes_are_numpys():
    x = _specials((30000, 3), 8)
    assert elements._norm_rows(x).tobytes() == np.linalg.norm(x, axis=1).tobytes()
    assert elements._col_min(x).tobytes() == x.min(0).tobytes()
    assert elements._col_max(x).tobytes() == x.max(0).tobytes()


def test_tri_areas_are_the_scenes():
    from radiosity_cl.radiosity import testscenes

    sc = testscenes.cornell_like()
    assert elements._tri_areas(sc.vertices, sc.triangles).tobytes() == sc.tri_areas().tobytes()
    rng = np.random.default_rng(9)
    sc.vertices = rng.standard_normal((500, 3)).astype(np.float32)
    sc.triangles = rng.integers(0, 500, (2000, 3)).astype(np.int32)
    assert elements._tri_areas(sc.vertices, sc.triangles).tobytes() == sc.tri_areas().tobytes()
