"""Small scenes built from arrays, whose form factors or radiosity have closed forms.

Why: the radiosity tests and benchmarks need exact geometry (opposed and perpendicular unit
squares, coaxial disks, a sphere seen from inside, a closed box) without going through the
scene loader, so the oracles (Howell's catalogue, furnaces) apply exactly.
"""

from __future__ import annotations

import numpy as np

from ..scene.scene import BSDF, Scene, Shape


def quads_scene(quads, rho=0.5, emission=None, twosided=False, kind="rectangle") -> Scene:
    """One rectangle shape per quad; *quads* is a list of (4, 3) corner arrays, counter-clockwise
    seen from the front (normal = (c1 - c0) x (c3 - c0)). *rho*/*emission*: per quad or shared."""
    verts, tris, tri_shape, shapes, bsdfs = [], [], [], [], []
    n = len(quads)
    rho = (
        np.broadcast_to(np.asarray(rho, np.float32), (n, 3))
        if np.ndim(rho) < 2
        else np.asarray(rho, np.float32)
    )
    em = (
        np.zeros((n, 3), np.float32)
        if emission is None
        else (
            np.broadcast_to(np.asarray(emission, np.float32), (n, 3))
            if np.ndim(emission) < 2
            else np.asarray(emission, np.float32)
        )
    )
    for i, q in enumerate(quads):
        b = 4 * i
        verts.append(np.asarray(q, np.float32))
        tris += [[b, b + 1, b + 2], [b, b + 2, b + 3]]
        tri_shape += [i, i]
        bsdfs.append(BSDF("diffuse", id=f"m{i}", twosided=twosided, reflectance=rho[i].copy()))
        shapes.append(
            Shape(
                f"q{i}",
                kind,
                i,
                2 * i,
                2,
                emission=em[i].copy(),
                quads=np.array([[b, b + 1, b + 2, b + 3]], np.int32),
            )
        )
    return Scene(
        np.concatenate(verts), np.array(tris, np.int32), np.array(tri_shape, np.int32), shapes, bsdfs
    )


def opposed_squares(distance=1.0) -> Scene:
    """Unit squares at z=0 (facing +z) and z=distance (facing -z); F_01 = 0.199825 at distance 1."""
    d = distance
    return quads_scene(
        [[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 0, d], [0, 1, d], [1, 1, d], [1, 0, d]]]
    )


def perpendicular_squares() -> Scene:
    """Unit squares sharing the edge x=z=0: z=0 facing +z, x=0 facing +x; F_01 = 0.200044."""
    return quads_scene(
        [[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 0, 0], [0, 1, 0], [0, 1, 1], [0, 0, 1]]]
    )


def box_quads(size=1.0, inward=True):
    """The six faces of an axis-aligned cube [-s/2, s/2]^3 as CCW quads (normals inward or outward)."""
    h = size / 2
    c = np.array([[x, y, z] for x in (-h, h) for y in (-h, h) for z in (-h, h)], np.float64)

    def idx(x, y, z):
        return 4 * x + 2 * y + z

    faces = [  # outward CCW
        [idx(0, 0, 0), idx(0, 0, 1), idx(0, 1, 1), idx(0, 1, 0)],  # -x
        [idx(1, 0, 0), idx(1, 1, 0), idx(1, 1, 1), idx(1, 0, 1)],  # +x
        [idx(0, 0, 0), idx(1, 0, 0), idx(1, 0, 1), idx(0, 0, 1)],  # -y
        [idx(0, 1, 0), idx(0, 1, 1), idx(1, 1, 1), idx(1, 1, 0)],  # +y
        [idx(0, 0, 0), idx(0, 1, 0), idx(1, 1, 0), idx(1, 0, 0)],  # -z
        [idx(0, 0, 1), idx(1, 0, 1), idx(1, 1, 1), idx(0, 1, 1)],  # +z
    ]
    quads = [c[f] for f in faces]
    if inward:
        quads = [q[::-1] for q in quads]
    return quads


def closed_box(size=1.0, rho=0.5, emission=None, rotation=None) -> Scene:
    """A closed cube seen from inside (six rectangle shapes, normals inward)."""
    quads = box_quads(size)
    if rotation is not None:
        R = np.asarray(rotation, np.float64)
        quads = [q @ R.T for q in quads]
    return quads_scene(quads, rho=rho, emission=emission)


def cube_shape_box(size=1.0, rho=0.5, emission=None) -> Scene:
    """A closed cube as ONE 'cube' shape with six quads (the loader's cube layout), normals inward."""
    quads = box_quads(size)
    verts = np.concatenate(quads).astype(np.float32)
    q = np.arange(24, dtype=np.int32).reshape(6, 4)
    tris = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]], 1).reshape(-1, 3)
    bsdf = BSDF("diffuse", reflectance=np.broadcast_to(np.asarray(rho, np.float32), (3,)).copy())
    em = (
        np.zeros(3, np.float32)
        if emission is None
        else np.broadcast_to(np.asarray(emission, np.float32), (3,)).copy()
    )
    shape = Shape("cube", "cube", 0, 0, len(tris), emission=em, quads=q)
    return Scene(verts, tris.astype(np.int32), np.zeros(len(tris), np.int32), [shape], [bsdf])


def disk_triangles(radius, z, up=True, segments=256, first=0):
    ang = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    v = np.zeros((segments + 1, 3))
    v[1:, 0] = radius * np.cos(ang)
    v[1:, 1] = radius * np.sin(ang)
    v[:, 2] = z
    i = np.arange(segments)
    t = np.stack([np.zeros(segments, int), 1 + i, 1 + (i + 1) % segments], 1)
    if not up:
        t = t[:, [0, 2, 1]]
    return v, t + first


def coaxial_disks(r1=0.1, r2=0.2, h=0.5, segments=256) -> Scene:
    """Disk r1 at z=0 facing +z and disk r2 at z=h facing -z (two 'disk' shapes); F_01 = 0.1339
    for (0.1, 0.2, 0.5)."""
    v1, t1 = disk_triangles(r1, 0.0, True, segments)
    v2, t2 = disk_triangles(r2, h, False, segments, first=len(v1))
    v = np.concatenate([v1, v2]).astype(np.float32)
    t = np.concatenate([t1, t2]).astype(np.int32)
    shapes = [Shape("d0", "disk", 0, 0, len(t1)), Shape("d1", "disk", 0, len(t1), len(t2))]
    return Scene(v, t, np.r_[np.zeros(len(t1)), np.ones(len(t2))].astype(np.int32), shapes, [BSDF("diffuse")])


def sphere_inside(subdivisions=3, radius=1.0, rho=0.5, emission=None) -> Scene:
    """An icosphere seen from inside (winding flipped so normals point inward), one 'sphere' shape."""
    import trimesh  # noqa: PLC0415 (seconds to import; only this scene needs it)

    s = trimesh.creation.icosphere(subdivisions, radius)
    return Scene.from_triangles(
        s.vertices, s.faces[:, ::-1], reflectance=rho, emission=emission, kind="sphere"
    )


def cornell_like(rho_white=0.7, light=10.0) -> Scene:
    """An open-front box (5 walls, red/green sides), a ceiling light and a floating block: small
    scene with emitters, occlusion, escaped rays and coloured reflectance."""
    w = [  # floor, ceiling, back, left, right (CCW from inside)
        [[0, 0, 0], [0, 0, 1], [1, 0, 1], [1, 0, 0]],
        [[0, 1, 0], [1, 1, 0], [1, 1, 1], [0, 1, 1]],
        [[0, 0, 1], [0, 1, 1], [1, 1, 1], [1, 0, 1]],
        [[0, 0, 0], [0, 1, 0], [0, 1, 1], [0, 0, 1]],
        [[1, 0, 0], [1, 0, 1], [1, 1, 1], [1, 1, 0]],
        [[0.4, 0.999, 0.4], [0.6, 0.999, 0.4], [0.6, 0.999, 0.6], [0.4, 0.999, 0.6]],  # light, facing down
        [[0.3, 0.3, 0.3], [0.3, 0.3, 0.6], [0.6, 0.3, 0.6], [0.6, 0.3, 0.3]],  # block top (facing up)
        [[0.3, 0.3, 0.3], [0.6, 0.3, 0.3], [0.6, 0.3, 0.6], [0.3, 0.3, 0.6]],  # block bottom (facing down)
    ]
    wt = [rho_white] * 3
    rho = [wt, wt, wt, [0.6, 0.1, 0.1], [0.1, 0.6, 0.1], [0.0, 0.0, 0.0], wt, wt]
    em = [[0, 0, 0]] * 5 + [[light, light, light]] + [[0, 0, 0]] * 2
    return quads_scene(w, rho=rho, emission=em)
