"""Benchmark error metrics against values computed by hand (no OpenCL)."""

from __future__ import annotations

import numpy as np
import pytest

from radiosity_cl.bench import metrics


def test_relmse_hand_values():
    # one pixel, three channels: (x, r) = (1, 0), (2, 1), (0.5, 0.5)
    x = np.array([[[1.0, 2.0, 0.5]]], np.float32)
    r = np.array([[[0.0, 1.0, 0.5]]], np.float32)
    # (1-0)^2/(0+0.01) = 100; (2-1)^2/(1+0.01) = 1/1.01; 0
    expected = (100.0 + 1.0 / 1.01 + 0.0) / 3.0
    assert metrics.relmse(x, r) == pytest.approx(expected, rel=1e-12)


def test_mare_hand_values():
    x = np.array([[[1.0, 2.0, 0.5]]], np.float32)
    r = np.array([[[0.0, 1.0, 0.5]]], np.float32)
    # |1-0|/(0+0.01) = 100; |2-1|/(1+0.01) = 1/1.01; 0
    assert metrics.mare(x, r) == pytest.approx((100.0 + 1.0 / 1.01) / 3.0, rel=1e-12)


def test_metrics_average_over_pixels_and_channels():
    # 2x1 image: first pixel exact, second off by 0.1 at reference 1 in every channel
    r = np.ones((2, 1, 3), np.float32)
    x = r.copy()
    x[1] += 0.1
    assert metrics.relmse(x, r) == pytest.approx(0.5 * 0.01 / 1.01, rel=1e-6)
    assert metrics.mare(x, r) == pytest.approx(0.5 * 0.1 / 1.01, rel=1e-6)


def test_metrics_are_zero_for_identical_and_symmetric_in_sign():
    rng = np.random.default_rng(1)
    r = rng.random((4, 5, 3)).astype(np.float32)
    assert metrics.relmse(r, r) == 0.0 and metrics.mare(r, r) == 0.0
    d = 0.05
    assert metrics.relmse(r + d, r) == pytest.approx(metrics.relmse(r - d, r), rel=1e-5)


def test_relmse_of_noise_matches_its_expectation():
    # x = r + N(0, s^2): E[relMSE] = s^2 * mean(1/(r^2+0.01)); the sample mean over 3*10^5 values has a
    # relative standard error of sqrt(2/n) ~ 0.26%, so 2% is a > 7 sigma tolerance.
    rng = np.random.default_rng(2)
    r = np.full((200, 500, 3), 0.3)
    s = 0.02
    x = r + rng.normal(0, s, r.shape)
    assert metrics.relmse(x, r) == pytest.approx(s * s / (0.09 + 0.01), rel=0.02)


def test_reference_floor_hand_value():
    r = np.array([[[0.0, 1.0, 3.0]]])
    var = np.array([[[0.01, 0.101, 0.0]]])
    assert metrics.reference_floor(r, var) == pytest.approx((1.0 + 0.1 + 0.0) / 3.0, rel=1e-12)


def test_shape_mismatch_is_an_error():
    with pytest.raises(ValueError, match="shape"):
        metrics.relmse(np.zeros((2, 2, 3)), np.zeros((2, 3, 3)))


def test_nonfinite_pixels_never_score_as_finite():
    r = np.ones((2, 2, 3), np.float32)
    x = r.copy()
    x[0, 0, 1] = np.nan
    out = metrics.image_errors(x, r)
    assert out["relmse"] is None and out["mare"] is None
    assert out["nonfinite"] == pytest.approx(1 / 12)
    x[0, 0, 1] = 1.0
    ok = metrics.image_errors(x, r, variance=np.zeros_like(r))
    assert ok["relmse"] == 0.0 and ok["reference_floor"] == 0.0 and ok["nonfinite"] == 0.0


def test_flip_is_optional():
    r = np.full((8, 8, 3), 0.5, np.float32)
    if not metrics.flip_available():
        assert metrics.flip(r, r) is None
        assert metrics.image_errors(r, r)["flip"] is None
        return
    assert metrics.flip(r, r) == pytest.approx(0.0, abs=1e-6)
    assert metrics.flip(r * 3.0, r) > 0.05
