"""Shared helpers of the robustness suite (issue 7): scene transforms, noise-aware image statistics.

Why: several hard cases compare two renders that must agree "within noise"; the statistic and its
null distribution are defined once here so every test uses the same, stated tolerance.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from tests.conftest import ROOT

CORNELL = ROOT / "scenes" / "cornell_box" / "scene.xml"


def rotation(axis, degrees):
    """Rodrigues rotation matrix (float64 3x3) about *axis* (normalised here) by *degrees*."""
    a = np.asarray(axis, np.float64)
    a = a / np.linalg.norm(a)
    t = np.radians(degrees)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K


#: an "arbitrary" rotation: no axis aligned with a coordinate axis, angle not a round number
ARBITRARY_R = rotation([0.31, -0.52, 0.79], 37.3)


def affine(R=None, t=(0, 0, 0)):
    M = np.eye(4)
    if R is not None:
        M[:3, :3] = R
    M[:3, 3] = t
    return M


def transformed_xml(path: Path, M: np.ndarray) -> str:
    """The XML text of scene *path* with the world transform *M* applied after every shape's and
    sensor's own ``to_world`` (a ``<matrix>`` appended; one added where a shape has none)."""
    tree = ET.parse(path)
    root = tree.getroot()
    value = " ".join(repr(float(x)) for x in np.asarray(M, np.float64).ravel())
    for el in list(root.iter("shape")) + list(root.iter("sensor")):
        tf = next((c for c in el if c.tag == "transform" and c.get("name") == "to_world"), None)
        if tf is None:
            tf = ET.SubElement(el, "transform", name="to_world")
        ET.SubElement(tf, "matrix", value=value)
    return ET.tostring(root, encoding="unicode")


def load_transformed(path: Path, M: np.ndarray, **defines):
    from radiosity_cl.scene import loader

    return loader.load_string(transformed_xml(path, M), base_dir=Path(path).parent, **defines)


def two_sample_stats(a, b):
    """Agreement of two stacks of independent renders (n, H, W, 3), each render an unbiased
    estimate of its position's image.

    Returns ``(z_mean, mean_t2)``:
    - ``z_mean``: the difference of the two stacks' mean relative brightness (each pixel-channel
      divided by the pooled mean of both stacks there) over its standard error from the spread
      across renders: a t statistic with na + nb - 2 degrees of freedom (|t| > 5 with 10 dof:
      p = 5e-4); a uniform bias of a few percent moves it by several units;
    - ``mean_t2``: the mean over pixel-channels of t^2 = (mean_a - mean_b)^2 / (var_a/na + var_b/nb)
      (pixel-channels where both stacks are constant and equal are left out; a constant mismatch
      is infinite). Under H0 each t^2 has expectation about (n-2)/(n-4) = 1.25 (Welch, n = na + nb
      = 12) and the mean over hundreds of pixel-channels stays well under 2; a leak, a hole or
      acne in a few percent of the pixels makes it large.
    """
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    na, nb = len(a), len(b)
    d = a.mean(0) - b.mean(0)
    var_d = a.var(0, ddof=1) / na + b.var(0, ddof=1) / nb
    # per-render means of the image relative to the pooled per-pixel mean (so the few bright
    # emitter pixels do not swamp the rest): independent across renders, so their spread gives
    # the standard error of the difference (a t statistic with na + nb - 2 degrees of freedom)
    pooled = np.concatenate([a, b]).mean(0)
    w = np.where(pooled > 0, 1.0 / np.where(pooled > 0, pooled, 1.0), 0.0)
    ma, mb = (a * w).mean(axis=(1, 2, 3)), (b * w).mean(axis=(1, 2, 3))
    se = np.sqrt(ma.var(ddof=1) / na + mb.var(ddof=1) / nb)
    z = float((ma.mean() - mb.mean()) / se) if se > 0 else (0.0 if ma.mean() == mb.mean() else np.inf)
    live = (var_d > 0) | (d != 0)
    with np.errstate(divide="ignore"):
        t2 = np.where(var_d[live] > 0, d[live] ** 2 / np.where(var_d[live] > 0, var_d[live], 1.0), np.inf)
    return z, float(t2.mean()) if t2.size else 0.0
