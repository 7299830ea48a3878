"""Small hand-built scenes for the render tests (no loader needed): a Cornell-like box, a
closed furnace box, a receiver plane under a square light.

Why here: render tests need scenes whose geometry the test also knows exactly (for closed-form
oracles), independent of the XML loader.
"""

from __future__ import annotations

import numpy as np

from radiosity_cl.scene.scene import BSDF, Camera, Scene, Shape


def lookat(origin, target, up):
    """Mitsuba's look_at: camera-to-world with columns (left, up, forward, origin)."""
    o, t, u = (np.asarray(x, np.float64) for x in (origin, target, up))
    d = t - o
    d /= np.linalg.norm(d)
    left = np.cross(u, d)
    left /= np.linalg.norm(left)
    nu = np.cross(d, left)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = left, nu, d, o
    return m


class Builder:
    """Accumulates quads (as two triangles, counter-clockwise seen from the normal side)."""

    def __init__(self):
        self.verts, self.tris, self.tri_shape, self.shapes, self.bsdfs = [], [], [], [], []

    def bsdf(self, rgb, type="diffuse", **kw):
        self.bsdfs.append(BSDF(type, reflectance=np.asarray(rgb, np.float32) * np.ones(3, np.float32), **kw))
        return len(self.bsdfs) - 1

    def quad(self, name, p0, p1, p2, p3, bsdf, emission=None):
        """p0..p3 counter-clockwise around the normal (p1-p0) x (p3-p0)."""
        base = len(self.verts)
        self.verts += [p0, p1, p2, p3]
        first = len(self.tris)
        self.tris += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
        self.tri_shape += [len(self.shapes)] * 2
        em = (
            np.zeros(3, np.float32)
            if emission is None
            else np.asarray(emission, np.float32) * np.ones(3, np.float32)
        )
        self.shapes.append(
            Shape(
                name,
                "rectangle",
                bsdf,
                first,
                2,
                emission=em,
                quads=np.array([[base, base + 1, base + 2, base + 3]], np.int32),
            )
        )

    def scene(self, camera=None):
        return Scene(
            np.asarray(self.verts, np.float32),
            np.asarray(self.tris, np.int32),
            np.asarray(self.tri_shape, np.int32),
            self.shapes,
            self.bsdfs,
            camera=camera,
        )


def cornell(width=32, height=32, light=(17.0, 12.0, 4.0), white=0.73, spp=4):
    """A unit-ish Cornell box (x, y in [-1, 1], z in [-1, 1], open at z = -1) with a ceiling light."""
    b = Builder()
    w = b.bsdf(white)
    r = b.bsdf((0.63, 0.065, 0.05))
    g = b.bsdf((0.14, 0.45, 0.091))
    lb = b.bsdf(0.78)
    b.quad("floor", [-1, -1, -1], [-1, -1, 1], [1, -1, 1], [1, -1, -1], w)
    b.quad("ceiling", [-1, 1, -1], [1, 1, -1], [1, 1, 1], [-1, 1, 1], w)
    b.quad("back", [-1, -1, 1], [-1, 1, 1], [1, 1, 1], [1, -1, 1], w)
    b.quad("left", [-1, -1, -1], [-1, 1, -1], [-1, 1, 1], [-1, -1, 1], r)
    b.quad("right", [1, -1, -1], [1, -1, 1], [1, 1, 1], [1, 1, -1], g)
    y = 0.995
    b.quad(
        "light", [-0.25, y, -0.25], [0.25, y, -0.25], [0.25, y, 0.25], [-0.25, y, 0.25], lb, emission=light
    )
    cam = Camera(
        to_world=lookat([0, 0, -3.4], [0, 0, 0], [0, 1, 0]),
        fov=39.3077,
        width=width,
        height=height,
        rfilter="box",
        spp=spp,
    )
    return b.scene(cam)


def furnace(rho=0.5, radiance=1.0, width=8, height=8):
    """A closed cube [-1,1]^3, normals inwards, every face rho and emitting *radiance*; camera inside."""
    b = Builder()
    m = b.bsdf(rho)
    b.quad("floor", [-1, -1, -1], [-1, -1, 1], [1, -1, 1], [1, -1, -1], m, emission=radiance)
    b.quad("ceiling", [-1, 1, -1], [1, 1, -1], [1, 1, 1], [-1, 1, 1], m, emission=radiance)
    b.quad("back", [-1, -1, 1], [-1, 1, 1], [1, 1, 1], [1, -1, 1], m, emission=radiance)
    b.quad("front", [-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1], m, emission=radiance)
    b.quad("left", [-1, -1, -1], [-1, 1, -1], [-1, 1, 1], [-1, -1, 1], m, emission=radiance)
    b.quad("right", [1, -1, -1], [1, -1, 1], [1, 1, 1], [1, 1, -1], m, emission=radiance)
    cam = Camera(
        to_world=lookat([0.1, -0.2, -0.3], [0.5, 0.3, 1], [0, 1, 0]),
        fov=60,
        width=width,
        height=height,
        rfilter="box",
    )
    return b.scene(cam)
