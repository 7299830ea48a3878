"""Image error metrics against a reference: relMSE, mean absolute relative error, FLIP.

Why: one place that defines the numbers the benchmark reports, so every row, plot and
``--compare`` means the same thing. All metrics take linear float HxWx3 images of the same
shape, are computed in float64 per channel and averaged over every pixel and channel.

- relMSE  = mean over pixels and channels of (x - r)^2 / (r^2 + 0.01)
- MARE    = mean over pixels and channels of |x - r| / (|r| + 0.01)
  (the same 0.01 guard as relMSE keeps black reference pixels from dominating)
- FLIP    = mean HDR-FLIP error (NVIDIA's ``flip-evaluator`` package), or None when the package
  is not installed (it is optional: nothing else depends on it)
- reference noise floor = mean of var(r) / (r^2 + 0.01): the relMSE that the reference's own
  Monte Carlo noise contributes (the expected relMSE of a perfect image against this
  reference), when the reference comes with a per-pixel variance of its mean.
"""

from __future__ import annotations

import numpy as np

#: The guard added to the squared (relMSE) or absolute (MARE) reference value.
EPSILON = 0.01


def _pair(x, r) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(x, dtype=np.float64)
    r = np.asarray(r, dtype=np.float64)
    if x.shape != r.shape:
        raise ValueError(f"image shape {x.shape} differs from reference shape {r.shape}")
    if x.size == 0:
        raise ValueError("empty image")
    return x, r


def relmse(x, r, eps: float = EPSILON) -> float:
    """Relative mean squared error: mean((x - r)^2 / (r^2 + eps)) over pixels and channels."""
    x, r = _pair(x, r)
    return float(np.mean((x - r) ** 2 / (r * r + eps)))


def mare(x, r, eps: float = EPSILON) -> float:
    """Mean absolute relative error: mean(|x - r| / (|r| + eps)) over pixels and channels."""
    x, r = _pair(x, r)
    return float(np.mean(np.abs(x - r) / (np.abs(r) + eps)))


def reference_floor(r, variance, eps: float = EPSILON) -> float:
    """relMSE contributed by the reference's own noise: mean(var / (r^2 + eps))."""
    r, v = _pair(r, variance)
    return float(np.mean(v / (r * r + eps)))


def flip_available() -> bool:
    try:
        import flip_evaluator  # noqa: F401
    except ImportError:
        return False
    return True


def flip(x, r) -> float | None:
    """Mean HDR-FLIP error of *x* against *r*, or None when ``flip-evaluator`` is absent."""
    try:
        import flip_evaluator as flip_mod
    except ImportError:
        return None
    x, r = _pair(x, r)
    _, mean_error, _ = flip_mod.evaluate(
        np.ascontiguousarray(r, dtype=np.float32), np.ascontiguousarray(x, dtype=np.float32), "HDR"
    )
    return float(mean_error)


def nonfinite_fraction(x) -> float:
    """Share of values that are NaN or infinite (a broken image must not score as finite)."""
    x = np.asarray(x)
    return float(np.mean(~np.isfinite(x))) if x.size else 0.0


def image_errors(x, r, variance=None, with_flip: bool = True) -> dict:
    """All metrics of *x* against *r* as the ``error`` object of a benchmark row.

    Non-finite pixels of *x* are never silently dropped: relMSE/MARE/FLIP are then None (JSON
    has no infinity) and ``nonfinite`` gives their share; ``--compare`` treats that as a regression.
    """
    bad = nonfinite_fraction(x)
    if bad > 0:
        out = dict(relmse=None, mare=None, flip=None, nonfinite=bad)
    else:
        out = dict(
            relmse=relmse(x, r), mare=mare(x, r), flip=flip(x, r) if with_flip else None, nonfinite=0.0
        )
    out["reference_floor"] = reference_floor(r, variance) if variance is not None else None
    return out
