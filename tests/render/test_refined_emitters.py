"""The radiosity methods' direct light where the radiosity mesh cuts the emitters into many triangles.

Why: the render methods that take a solution trace its mesh (its triangles carry the element ids),
emitters included, and pick emitters for their shadow rays from that mesh's tables, built for the
mesh's scene features (a light tree or not, render/buffers.py), while the kernel's build features
came from the scene's and the mesh's together. Where the two disagreed (a light tree for the scene's
176 emitting triangles of the office, none for the 737 of its 4000-element mesh, past the tree's
limit of 512 at the time), the kernel read the power CDF as a tree: two-pass's direct light on the
office fell to 27% of its value. The mesh's scene now counts its source's emitters for the tree
(Scene.source_emitters), so the two agree; this test keeps the case of a light cut into many mesh
triangles against a closed form.

Oracle: Lambert's closed form (tests/lambert_oracle.py) for a diffuse floor under a square light
made of 20 emitting quads (40 triangles; over 800 in the mesh), reflected radiance rho L_e F.
Nothing else reflects (black emitters, one flat floor), so H_indirect is 0 and `two-pass` and
`rushmeier` render exactly the direct light. One 1x1 pixel with a 0.001 degree field of view (as
test_direct_lambert); tolerance 4 standard errors from independent seeds plus 1e-4 relative for
float32.
"""

from __future__ import annotations

import numpy as np
import pytest

from radiosity_cl.radiosity import api as rapi
from radiosity_cl.render import api
from radiosity_cl.scene.scene import Camera
from scenes import Builder, lookat
from tests.lambert_oracle import lambert_ff

RHO = 0.6
LE = 5.0
X0, X1, Z0, Z1, Y = 0.05, 0.55, -0.15, 0.35, 1.0
GRID = (5, 4)  # emitting quads along x, z


def scene_with_tiled_light():
    b = Builder()
    b.quad("floor", [-0.3, 0, -0.5], [-0.3, 0, 0.7], [0.9, 0, 0.7], [0.9, 0, -0.5], b.bsdf(RHO))
    black = b.bsdf(0.0)
    xs, zs = np.linspace(X0, X1, GRID[0] + 1), np.linspace(Z0, Z1, GRID[1] + 1)
    for i in range(GRID[0]):
        for k in range(GRID[1]):
            a, c, z, w = xs[i], xs[i + 1], zs[k], zs[k + 1]
            # counter-clockwise about -y (facing the floor)
            b.quad(f"light{i}_{k}", [c, Y, z], [c, Y, w], [a, Y, w], [a, Y, z], black, emission=LE)
    return b.scene()


@pytest.fixture(scope="module")
def tiled(request):
    return scene_with_tiled_light()


@pytest.mark.parametrize("method", ["two-pass", "rushmeier"])
def test_direct_light_through_a_mesh_past_the_light_tree(ctx, tiled, method):
    sol = rapi.solve(ctx, tiled, element_size=0.03, rays_per_element=16, solver="jacobi", seed=1)
    # the case: the mesh cuts the light into many more triangles than the scene has
    assert int(np.count_nonzero(sol.mesh.scene.tri_emission().max(1) > 0)) > 512
    x = np.array([0.3, 0.0, 0.1])
    light = np.array([[X1, Y, Z0], [X1, Y, Z1], [X0, Y, Z1], [X0, Y, Z0]])
    exact = RHO * LE * abs(lambert_ff(x, np.array([0, 1.0, 0]), light))
    tiled.camera = Camera(
        to_world=lookat([-0.6, 0.8, -0.9], x, [0, 1, 0]), fov=0.001, width=1, height=1, rfilter="box"
    )
    vals = [
        api.render(ctx, tiled, method=method, spp=256, shadow_rays=4, seed=s, solution=sol)[0][0, 0, 0]
        for s in range(8)
    ]
    mean, se = float(np.mean(vals)), float(np.std(vals, ddof=1) / np.sqrt(len(vals)))
    assert abs(mean - exact) <= 4 * se + 1e-4 * exact, (mean, exact, se)
