"""Generated scenes for BVH tests: a bathroom-like room that mixes huge and tiny triangles.

Why: the bathroom (scenes/bathroom, 592k triangles) has walls a few metres wide beside fittings
whose triangles are millimetres across; Morton-order builders group triangles by position only
and trace such scenes markedly slower than SAH ones, so the builder's quality is tested here.
"""

import numpy as np


def bathroom_like(rng, fittings=12, per_fitting=400, panels=40):
    """float32 vertices, int64 triangles: a closed 4 x 2.5 x 3 room (12 triangles), *panels*
    big thin slabs across it (tiles, mirror, bath sides: 2 triangles each, 0.3-2 m), and
    *fittings* blobs of *per_fitting* tiny triangles (1-20 mm) around random points, half of
    them on a wall (taps, screws) and some inside the panels' boxes."""
    verts, faces = [], []

    def add(v, f):
        faces.append(np.asarray(f, np.int64) + sum(len(x) for x in verts))
        verts.append(np.asarray(v, np.float64))

    lo, hi = np.array([-2.0, 0.0, -1.5]), np.array([2.0, 2.5, 1.5])
    corners = np.array([[(hi if (i >> a) & 1 else lo)[a] for a in range(3)] for i in range(8)])
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    add(corners, [f for a, b, c, d in quads for f in ((a, b, c), (a, c, d))])
    for _ in range(panels):
        c = rng.uniform(lo, hi)
        size = rng.uniform(0.3, 2.0, 3) * (rng.permutation([1.0, 1.0, 0.01]))
        p = c + np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]]) * size / 2
        axis = rng.integers(3)
        p = np.roll(p, axis, axis=1)
        add(p, [(0, 1, 2), (0, 2, 3)])
    for i in range(fittings):
        c = rng.uniform(lo + 0.2, hi - 0.2)
        if i % 2 == 0:  # on a wall
            a = rng.integers(3)
            c[a] = lo[a] + 0.01
        cen = c + rng.normal(0, 0.03, (per_fitting, 1, 3))
        size = np.exp(rng.uniform(np.log(1e-3), np.log(2e-2), (per_fitting, 1, 1)))
        add(
            (cen + rng.normal(size=(per_fitting, 3, 3)) * size).reshape(-1, 3),
            np.arange(3 * per_fitting).reshape(-1, 3),
        )
    return np.concatenate(verts).astype(np.float32), np.concatenate(faces)
