"""Lambert's point-to-polygon form factor in numpy float64: the test oracle of the kernels' gather
(tests/kernels/test_lambert.py checks it against Howell B-3, coaxial disks and horizon clipping) and of
direct light (tests/render/test_direct_lambert.py). Written from the formula (acos of unit vectors), not
from the kernel's atan2 form."""

from __future__ import annotations

import numpy as np


def clip_to_upper(poly, x, n):
    """Sutherland-Hodgman clip of polygon (K, 3) to the half-space n.(p - x) >= 0."""
    out = []
    K = len(poly)
    h = (poly - x) @ n
    for i in range(K):
        j = (i + 1) % K
        if h[i] >= 0:
            out.append(poly[i])
        if (h[i] >= 0) != (h[j] >= 0):
            t = h[i] / (h[i] - h[j])
            out.append(poly[i] + t * (poly[j] - poly[i]))
    return np.array(out, np.float64).reshape(-1, 3)


def lambert_ff(x, n, poly, clip=True):
    """F(dA at x, normal n -> polygon) = 1/(2 pi) sum_i Theta_i (n . Gamma_i), polygon counter-clockwise
    seen from its front (the side x is on). Gamma_i is the unit normal of the plane through x and
    edge i, oriented so that a polygon in front of x counts positively."""
    x = np.asarray(x, np.float64)
    n = np.asarray(n, np.float64)
    poly = np.asarray(poly, np.float64)
    if clip:
        poly = clip_to_upper(poly, x, n)
    if len(poly) < 3:
        return 0.0
    a = poly - x
    u = a / np.linalg.norm(a, axis=1, keepdims=True)
    total = 0.0
    for i in range(len(u)):
        ui, uj = u[i], u[(i + 1) % len(u)]
        g = np.cross(uj, ui)
        s = np.linalg.norm(g)
        if s == 0:
            continue
        theta = np.arccos(np.clip(ui @ uj, -1, 1))
        total += theta * (n @ g) / s
    return total / (2 * np.pi)
