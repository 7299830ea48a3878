"""Thin walls (issue 7 §1): two rooms separated by a zero-thickness wall, light in one room only.

Oracle (exact, from the geometry): with no opening, no light path joins room A (the lit room,
x in [0, 1]) to room B (x in [1, 2]), so every element of room B has radiosity exactly 0 and a
camera in room B sees an exactly black image, with every method. With an opening in the wall,
light reaches room B (both its radiosity and its image are > 0).

The wall is modelled three ways: one one-sided quad facing room A; two coincident one-sided
quads facing opposite ways (each room sees its own side: the classic zero-thickness wall whose
two faces are at the same distance from every ray); and one ``twosided`` quad.
"""

from __future__ import annotations

import numpy as np
import pytest

from radiosity_cl.radiosity import api as rapi
from radiosity_cl.render import api as render_api
from radiosity_cl.render import methods
from radiosity_cl.scene.scene import Camera
from tests.render.scenes import Builder, lookat


def two_rooms(wall="one-sided", opening=False):
    """Rooms A = [0,1]x[0,1]x[0,1] and B = [1,2]x[0,1]x[0,1] (all quads facing inwards), a light
    on A's ceiling, the wall at x = 1; *opening*: a 0.3 x 0.3 hole in the wall's middle."""
    b = Builder()
    white = b.bsdf(0.7)
    two = b.bsdf(0.7, twosided=True)
    black = b.bsdf(0.0)
    for room, x0 in (("A", 0.0), ("B", 1.0)):
        x1 = x0 + 1
        b.quad(f"{room}floor", [x0, 0, 0], [x0, 0, 1], [x1, 0, 1], [x1, 0, 0], white)
        b.quad(f"{room}ceiling", [x0, 1, 0], [x1, 1, 0], [x1, 1, 1], [x0, 1, 1], white)
        b.quad(f"{room}back", [x0, 0, 1], [x0, 1, 1], [x1, 1, 1], [x1, 0, 1], white)
        b.quad(f"{room}front", [x0, 0, 0], [x1, 0, 0], [x1, 1, 0], [x0, 1, 0], white)
    b.quad("Aleft", [0, 0, 0], [0, 1, 0], [0, 1, 1], [0, 0, 1], white)  # x = 0 facing +x
    b.quad("Bright", [2, 0, 0], [2, 0, 1], [2, 1, 1], [2, 1, 0], white)  # x = 2 facing -x
    b.quad(
        "light",
        [0.35, 0.999, 0.35],
        [0.65, 0.999, 0.35],
        [0.65, 0.999, 0.65],
        [0.35, 0.999, 0.65],
        black,
        emission=10.0,
    )
    # the wall at x = 1 as (y0, y1, z0, z1) panels, around the hole when there is one
    lo, hi = 0.35, 0.65
    panels = [(0, 1, 0, lo), (0, 1, hi, 1), (0, lo, lo, hi), (hi, 1, lo, hi)] if opening else [(0, 1, 0, 1)]
    for k, (y0, y1, z0, z1) in enumerate(panels):
        face_a = ([1, y0, z0], [1, y0, z1], [1, y1, z1], [1, y1, z0])  # normal -x: faces room A
        face_b = ([1, y0, z0], [1, y1, z0], [1, y1, z1], [1, y0, z1])  # normal +x: faces room B
        if wall == "one-sided":
            b.quad(f"wallA{k}", *face_a, white)
        elif wall == "coincident":
            b.quad(f"wallA{k}", *face_a, white)
            b.quad(f"wallB{k}", *face_b, white)
        elif wall == "twosided":
            b.quad(f"wallA{k}", *face_a, two)
        else:  # pragma: no cover
            raise ValueError(wall)
    # camera in room B looking at the wall (and the hole) from x = 1.9
    cam = Camera(
        to_world=lookat([1.9, 0.5, 0.5], [1.0, 0.5, 0.5], [0, 1, 0]),
        fov=80,
        width=12,
        height=12,
        rfilter="box",
    )
    return b.scene(cam)


def _room_b_elements(mesh):
    """Elements of room B: centroid x > 1 (strictly inside B), plus B's face of the wall."""
    names = [s.id for s in mesh.scene.shapes]
    in_b = mesh.centroid[:, 0] > 1.0 + 1e-6
    wall_b = np.array([names[s].startswith("wallB") for s in mesh.shape])
    return in_b | wall_b


WALLS = ["one-sided", "coincident", "twosided"]


@pytest.mark.parametrize("wall", WALLS)
def test_no_energy_through_a_closed_thin_wall(ctx, wall):
    scene = two_rooms(wall)
    sol = rapi.solve(ctx, scene, elements=200, rays_per_element=512, seed=4, solver="jacobi")
    in_b = _room_b_elements(sol.mesh)
    assert in_b.sum() > 20
    assert np.all(np.isfinite(sol.B))
    lit_a = sol.B[~in_b].sum()
    assert lit_a > 0
    assert sol.B[in_b].max() == 0.0, (wall, float(sol.B[in_b].max()))
    assert sol.H_indirect[in_b].max() == 0.0 and sol.H_direct[in_b].max() == 0.0
    for method in methods.names(debug=False):
        img, _ = render_api.render(ctx, scene, method=method, spp=4, solution=sol, seed=2)
        assert np.all(np.isfinite(img))
        # exact zero, except reichert with the coincident wall or the two-sided wall (whose back
        # elements are coplanar with its front ones): there the receiver points on B's wall face
        # lie in the plane of A's wall elements up to float32 rounding, and the point kernel's
        # cosine of ~1e-8 leaves ~1e-17 (float noise, not transport): bounded by one float32 ulp
        # of the brightest radiance in the scene
        limit = (
            0.0
            if not (method == "reichert" and wall in ("coincident", "twosided"))
            else float(np.finfo(np.float32).eps) * float(sol.B.max()) / np.pi
        )
        assert img.max() <= limit, (wall, method, float(img.max()), limit)


@pytest.mark.parametrize("wall", ["one-sided", "coincident", "twosided"])
def test_energy_through_an_opening(ctx, wall):
    scene = two_rooms(wall, opening=True)
    sol = rapi.solve(ctx, scene, elements=200, rays_per_element=512, seed=4, solver="jacobi")
    in_b = _room_b_elements(sol.mesh)
    # the light (0.3 x 0.3 at y = 1) sees room B's floor through the hole: B receives energy
    assert sol.B[in_b].sum() > 0 and sol.H_direct[in_b].max() > 0
    for method in ("direct", "two-pass", "reichert", "path"):
        img, _ = render_api.render(ctx, scene, method=method, spp=4, solution=sol, seed=2)
        assert np.all(np.isfinite(img)) and img.max() > 0, (wall, method)
