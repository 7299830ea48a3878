"""The point the loader recentres a scene on (``Scene.offset``).

Why: the device stores geometry in float32, whose absolute error grows with the distance from
the stored frame's origin: a vertex at distance r from ``offset`` is rounded by up to r * 2^-24.
The bounding-box centre keeps every vertex as close to ``offset`` as any single point can (half
the extent) and is the right choice for a compact scene; but one object far from the rest (a
light 1e6 away from a room) moves the box centre halfway out to it, and the room, now ~5e5 from
``offset``, keeps only ~0.03 units of precision. The far object is the one that can spare it:
it is far from everything that looks at it or receives its light.

Rule: the bulk of the scene is found with Tukey's (1977) "far out" fences on the vertices:
points beyond ``Q1 - 3 IQR`` or ``Q3 + 3 IQR`` on some axis are outliers (the IQR taken as the
largest of the per-axis interquartile ranges, so a flat scene does not make every point off its
plane an outlier). Vertices, not areas, are counted: a light far away must be large to light the
scene, so area would weigh it up, while fine detail, where precision matters, has many vertices.
The bounding-box centre is kept unless it leaves the bulk's vertices more than 2^4 times farther
from ``offset`` than the bulk's own box centre would (4 bits of 24); then the bulk's box centre
is used. A compact scene has no outliers and keeps its bounding-box centre exactly, so its
float32 geometry and images do not change.
"""

from __future__ import annotations

import numpy as np

#: Tukey's "far out" fence, in interquartile ranges beyond the quartiles
FENCE = 3.0
#: the bounding-box centre is kept while it costs the bulk at most this many bits of precision
KEEP_BITS = 4


def recentring_offset(points) -> np.ndarray:
    """float64 (3,): the point *points* (float64 (n, 3), every vertex of the scene, at shutter open
    and close) are stored relative to."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    lo, hi = p.min(axis=0), p.max(axis=0)
    centre = (lo + hi) / 2
    if len(p) < 4 or not np.isfinite(centre).all():
        return centre
    # quartiles of at most ~2^16 vertices (strided): the fences are 3 IQR wide, far coarser than
    # the sampling error, and a 4M-vertex mesh then costs its load no measurable time
    q1, q3 = np.percentile(p[:: max(1, len(p) >> 16)], [25, 75], axis=0)
    s = float((q3 - q1).max())
    if not s > 0:
        return centre
    bulk = np.all((p >= q1 - FENCE * s) & (p <= q3 + FENCE * s), axis=1)
    if bulk.all():
        return centre
    blo, bhi = p[bulk].min(axis=0), p[bulk].max(axis=0)
    bulk_centre = (blo + bhi) / 2
    half = float((bhi - blo).max()) / 2  # >= s / 2 > 0: the bulk spans the quartiles
    # largest |coordinate| of the bulk about each candidate, in the bulk's half extents
    cost = (float(np.abs(centre - bulk_centre).max()) + half) / half
    return centre if cost <= 2.0**KEEP_BITS else bulk_centre
