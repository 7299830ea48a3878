"""The benchmark's equal-time table (radiosity_cl/bench/report.py equal_time) on hand-made entries.

Oracle: a peer whose error is exactly c / t (an unbiased estimator), so its interpolated and its
extrapolated error at any time are c / t; the best setting within a budget picked by hand.
"""

from __future__ import annotations

import math

import pytest

from radiosity_cl.bench import report


def _e(method, time, relmse, spp=1, elements=None, kind="engine"):
    return dict(method=method, time=time, relmse=relmse, spp=spp, elements=elements, kind=kind)


PEER = [_e("mitsuba-path", t, 0.02 / t, kind="mitsuba") for t in (0.25, 1.0, 4.0, 16.0)]


@pytest.mark.parametrize("t", [0.25, 0.4, 1.0, 3.0, 16.0])
def test_peer_interpolation_is_exact_for_a_power_law(t):
    err, extra = report.peer_error_at(PEER, t)
    assert math.isclose(err, 0.02 / t, rel_tol=1e-12) and not extra


@pytest.mark.parametrize("t", [0.05, 40.0])
def test_peer_extrapolation_past_the_curve_has_slope_minus_one(t):
    err, extra = report.peer_error_at(PEER, t)
    assert math.isclose(err, 0.02 / t, rel_tol=1e-12) and extra


def test_peer_curve_with_a_kink_interpolates_log_linearly():
    peer = [_e("p", 1.0, 1e-2, kind="mitsuba"), _e("p", 100.0, 1e-4, kind="mitsuba")]
    assert math.isclose(report.peer_error_at(peer, 10.0)[0], 1e-3, rel_tol=1e-12)
    assert report.peer_error_at([], 1.0) == (None, False)


def test_equal_time_picks_each_methods_best_setting_within_the_budget():
    ents = [
        _e("two-pass", 0.5, 1e-3, spp=1, elements=64),
        _e("two-pass", 0.9, 4e-4, spp=4, elements=256),
        _e("two-pass", 3.0, 1e-4, spp=16, elements=1024),
        _e("path", 0.8, 3e-2, spp=4),
        _e("path", 1.5, 1e-2, spp=16),
    ]
    rows = report.equal_time(ents, PEER, [1.0, 2.0, 0.1])
    by = {(r["budget"], r["method"]): r for r in rows}
    assert set(by) == {(1.0, "two-pass"), (1.0, "path"), (2.0, "two-pass"), (2.0, "path")}
    r = by[(1.0, "two-pass")]
    assert r["entry"]["spp"] == 4 and r["entry"]["elements"] == 256  # not the slower 3 s one
    # Mitsuba at that setting's own time 0.9 s: 0.02 / 0.9
    assert math.isclose(r["ratio"], (0.02 / 0.9) / 4e-4, rel_tol=1e-12)
    assert by[(2.0, "path")]["entry"]["time"] == 1.5
    assert math.isclose(by[(2.0, "path")]["ratio"], (0.02 / 1.5) / 1e-2, rel_tol=1e-12)
    # within a budget, best ratio first
    one = [r["method"] for r in rows if r["budget"] == 1.0]
    assert one == ["two-pass", "path"]


def test_summary_and_plot_carry_the_equal_time_table(tmp_path):
    def row(method, kind, spp, t, err, elements=None):
        return dict(
            kind=kind,
            scene=dict(name="box"),
            device=dict(spec="cpu", name="CPU", platform="p", driver="d"),
            method=method,
            params=dict(spp=spp, elements=elements, width=8, height=8, shadow_rays=1, seed=0),
            seconds=dict(total=t, meshing=0.0, form_factors=0.0, solve=0.0, render=t, build=0.0),
            error=dict(relmse=err, mare=err),
            rays_per_s=None,
            memory=dict(device_bytes_peak=None),
            reference=dict(source="given"),
        )

    rows = [row("mitsuba-path", "mitsuba", s, 0.1 * s, 0.02 / (0.1 * s)) for s in (1, 4, 16, 64)]
    rows += [row("two-pass", "engine", 4, 0.5, 1e-3, 64), row("two-pass", "engine", 16, 1.8, 2e-4, 64)]
    doc = dict(rows=rows, config=dict(budgets=[1, 2]), machine={})
    md = report.summary_markdown(doc)
    assert "Equal time against Mitsuba 3" in md
    # 1 s: the 0.5 s setting, Mitsuba 0.02 / 0.5 = 0.04 there: ratio 40
    assert "| 1 | two-pass | 64 | 4 | 0.5000 | 0.001 | 0.04 | 40 |" in md
    assert "| 2 | two-pass | 64 | 16 | 1.8000 | 0.0002 | 0.01111 | 55.6 |" in md
    files = report.write_plots(doc, tmp_path)
    assert any(f.name == "equal_time_box_cpu.png" for f in files)
