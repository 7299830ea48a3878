#!/usr/bin/env python
"""Reichert gather throughput (kernels/gather.cl): printed numbers and ratios measured in one run.

Why: the gather is a dense pixels x elements product, so its number is pairs per second and the
share of the device's FMA peak it reaches; the peak is measured in the same run by a float16
``a*b+c`` kernel (``gather_fma_peak``, best of 4 and 8 independent chains), interleaved with the
gather runs so that a loaded machine slows both alike. Times are OpenCL profiling events (kernel
only, no transfers); each figure is the median of --repeat interleaved runs.

  1. unoccluded gather (visibility_samples=0): P receivers x M far-field elements, G pairs/s and
     GFLOP/s (gather.FLOPS_PER_PAIR flops a pair, counted by hand from the kernel) for each vector
     width (GATHER_W 8 and 16), and GFLOP/s / peak;
  2. the same with near-field Lambert on every pair (near_factor=inf): the scalar path's cost;
  3. with visibility: a closed box of k x k elements per wall (plus an occluding block), receivers
     on the floor, S shadow rays per pair with F > 0: time per pair, Mrays/s, and the cost ratio to
     the unoccluded gather of the same pairs, and the BVH's raw shadow-ray rate on the same scene
     (``raycast.occluded``, same number of rays) for scale.

    python benchmarks/gather.py [--points 65536] [--elements 4096] [--repeat 3] [--device D] [--json F]
    python benchmarks/gather.py --smoke   # tiny sizes, one repeat: seconds (the test suite)
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import types
from pathlib import Path

import numpy as np
import pyopencl as cl

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from radiosity_cl import Context  # noqa: E402
from radiosity_cl.render import gather  # noqa: E402
from radiosity_cl.scene.scene import Scene  # noqa: E402


def squares_solution(centre, normal, half, rng, scene=None, corners=None, verts=None):
    """A stand-in solution (the solution contract) of squares with the given centres/normals."""
    M = len(centre)
    t1 = np.cross(normal, rng.normal(size=(M, 3)))
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(normal, t1)
    if verts is None:
        verts = np.stack(
            [
                centre - half * t1 - half * t2,
                centre + half * t1 - half * t2,
                centre + half * t1 + half * t2,
                centre - half * t1 + half * t2,
            ],
            1,
        ).reshape(-1, 3)
        corners = np.arange(4 * M, dtype=np.int32).reshape(M, 4)
    mesh = types.SimpleNamespace(
        n_elements=M,
        area=np.full(M, (2 * half) ** 2, np.float32),
        normal=normal.astype(np.float32),
        centroid=centre.astype(np.float32),
        emission=np.zeros((M, 3), np.float32),
        corners=corners,
        rho=np.full((M, 3), 0.5, np.float32),
        scene=scene if scene is not None else types.SimpleNamespace(vertices=np.asarray(verts, np.float32)),
    )
    return types.SimpleNamespace(
        mesh=mesh, B=rng.uniform(0.1, 1, (M, 3)).astype(np.float32), E=np.zeros((M, 3), np.float32)
    )


def box_solution(k, rng):
    """Unit box [-1, 1]^3, each wall split into k x k inward-facing elements, and a block on the
    floor (part of the scene, so it occludes, but not an element)."""
    verts, quads, normals, centres = [], [], [], []
    g = np.linspace(-1, 1, k + 1)
    for axis in range(3):
        for sign in (-1.0, 1.0):
            u, v = [a for a in range(3) if a != axis]
            for i in range(k):
                for j in range(k):
                    q = []
                    for du, dv in ((0, 0), (1, 0), (1, 1), (0, 1)):
                        p = np.zeros(3)
                        p[axis] = sign
                        p[u], p[v] = g[i + du], g[j + dv]
                        q.append(p)
                    q = np.array(q)
                    n = np.zeros(3)
                    n[axis] = -sign
                    if np.cross(q[1] - q[0], q[2] - q[0]) @ n < 0:
                        q = q[::-1]
                    quads.append(np.arange(len(verts) * 4, len(verts) * 4 + 4))
                    verts.append(q)
                    normals.append(n)
                    centres.append(q.mean(0))
    V = np.concatenate(verts)
    corners = np.array(quads, np.int32).reshape(-1, 4)
    tris = np.concatenate([corners[:, [0, 1, 2]], corners[:, [0, 2, 3]]])
    # block: a cube [-0.3, 0.3] x [-0.3, 0.3] x [-1, -0.4] (12 triangles)
    b = np.array([[x, y, z] for x in (-0.3, 0.3) for y in (-0.3, 0.3) for z in (-1.0, -0.4)])
    bt = np.array(
        [
            [0, 1, 3],
            [0, 3, 2],
            [4, 6, 7],
            [4, 7, 5],
            [0, 4, 5],
            [0, 5, 1],
            [2, 3, 7],
            [2, 7, 6],
            [0, 2, 6],
            [0, 6, 4],
            [1, 5, 7],
            [1, 7, 3],
        ]
    ) + len(V)
    scene = Scene.from_triangles(np.concatenate([V, b]), np.concatenate([tris, bt]))
    M = len(corners)
    mesh = types.SimpleNamespace(
        n_elements=M,
        area=np.full(M, (2.0 / k) ** 2, np.float32),
        normal=np.array(normals, np.float32),
        centroid=np.array(centres, np.float32),
        emission=np.zeros((M, 3), np.float32),
        corners=corners,
        rho=np.full((M, 3), 0.5, np.float32),
        scene=scene,
    )
    return types.SimpleNamespace(
        mesh=mesh, B=rng.uniform(0.1, 1, (M, 3)).astype(np.float32), E=np.zeros((M, 3), np.float32)
    )


def device_points(ctx, x, n):
    mf = cl.mem_flags
    P = len(x)
    x4 = np.zeros((P, 4), np.float32)
    x4[:, :3] = x
    n4 = np.zeros((P, 4), np.float32)
    n4[:, :3] = n
    return (
        cl.Buffer(ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=x4),
        cl.Buffer(ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=n4),
        cl.Buffer(ctx.cl, mf.WRITE_ONLY, 16 * P),
    )


def event_s(ev):
    ev.wait()
    return (ev.profile.end - ev.profile.start) * 1e-9


def run_peak(ctx, chains, n_iter=20000, items=4096):
    """float16 a*b+c FLOP/s; n_iter makes it run ~0.1-0.5 s, as long as a gather run, so both see
    the same machine load."""
    prog = ctx.program("gather.cl", defines=gather.program_defines(GATHER_PEAK_CHAINS=chains))
    buf = cl.Buffer(ctx.cl, cl.mem_flags.WRITE_ONLY, 4 * items)
    ev = ctx.launch(
        "gather_fma_peak",
        cl.Kernel(prog, "gather_fma_peak"),
        (items,),
        (64,),
        np.int32(n_iter),
        np.float32(0.999),
        np.float32(0.001),
        buf,
    )
    return 2 * 16 * chains * n_iter * items / event_s(ev)


def run_gather(ctx, el, bufs, P, width, **kw):
    gather.WIDTH = width
    ev = gather.gather_indirect_device(ctx, el, *bufs[:2], P, bufs[2], **kw)
    return event_s(ev), ctx.launcher.records[-1].rays


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--points", type=int, default=65536)
    ap.add_argument("--elements", type=int, default=4096)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--box-k", type=int, default=8, help="visibility box: k x k elements per wall")
    ap.add_argument("--vis-points", type=int, default=4096)
    ap.add_argument("--vis-samples", type=int, default=1)
    ap.add_argument("--device", default=None)
    ap.add_argument("--json", default=None)
    ap.add_argument(
        "--peak-iterations",
        type=int,
        default=20000,
        help="a*b+c iterations of the peak kernel (~0.1-0.5 s at the default)",
    )
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="tiny sizes that check the script still works; its figures mean nothing",
    )
    args = ap.parse_args(argv)
    chains = (4, 8)
    if args.smoke:  # one peak variant: each chain count is a program build of its own
        args.points, args.elements, args.repeat = 1024, 256, 1
        args.box_k, args.vis_points, args.peak_iterations, chains = 2, 256, 200, (4,)

    ctx = Context(args.device)
    rng = np.random.default_rng(20261213)
    P, M = args.points, args.elements
    # far field: elements on a shell of radius 10 facing the receivers (|x| < 1)
    c = rng.normal(size=(M, 3))
    c /= np.linalg.norm(c, axis=1, keepdims=True)
    sol = squares_solution(10 * c, -c, 0.1, rng)
    x = rng.uniform(-1, 1, (P, 3))
    n = rng.normal(size=(P, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    el = gather.prepare_gather(ctx, sol)
    bufs = device_points(ctx, x, n)
    # a smaller set for the all-Lambert run (scalar path)
    Pn = max(gather.LOCAL, P // 16)

    vsol = box_solution(args.box_k, rng)
    Pv = args.vis_points
    xv = np.stack([rng.uniform(-0.95, 0.95, Pv), rng.uniform(-0.95, 0.95, Pv), np.full(Pv, -1.0)], 1)
    nv = np.tile([0.0, 0.0, 1.0], (Pv, 1))
    vel = gather.prepare_gather(ctx, vsol)
    vbufs = device_points(ctx, xv, nv)

    widths = (8, 16)
    for w in widths:  # warm-up: builds
        run_gather(ctx, el, bufs, gather.LOCAL, w, visibility_samples=0)
    run_gather(ctx, vel, vbufs, gather.LOCAL, gather.WIDTH, visibility_samples=args.vis_samples)
    for ch in chains:
        run_peak(ctx, ch, n_iter=100)

    t = {k: [] for k in ("peak", "near", "vis", "vis_free", *[f"w{w}" for w in widths])}
    rays = 0
    for _ in range(args.repeat):
        t["peak"].append(max(run_peak(ctx, ch, args.peak_iterations) for ch in chains))
        for w in widths:
            t[f"w{w}"].append(run_gather(ctx, el, bufs, P, w, visibility_samples=0)[0])
        t["near"].append(run_gather(ctx, el, bufs, Pn, 8, visibility_samples=0, near_factor=np.inf)[0])
        s, rays = run_gather(ctx, vel, vbufs, Pv, 8, visibility_samples=args.vis_samples)
        t["vis"].append(s)
        t["vis_free"].append(run_gather(ctx, vel, vbufs, Pv, 8, visibility_samples=0)[0])
    # the BVH's raw shadow-ray rate on the same scene (raycast.occluded, kernel time only): floor
    # receivers to random points on random elements, as many rays as the gather cast
    from radiosity_cl.geometry import raycast

    nr = max(rays, 1)
    src = xv[rng.integers(0, Pv, nr)] + [0, 0, 1e-4]
    ce = vsol.mesh.centroid[rng.integers(0, vsol.mesh.n_elements, nr)].astype(np.float64)
    tgt = ce + rng.uniform(-0.5, 0.5, (nr, 3)) * (2.0 / args.box_k) * (np.abs(ce) < 0.999)  # in the wall
    tgt = np.clip(tgt, -0.999, 0.999)
    t["raw"] = []
    for _ in range(args.repeat):
        since = len(ctx.launcher.records)
        raycast.occluded(ctx, vsol.mesh.scene, src, tgt - src, np.ones(nr, np.float32), frame="render")
        t["raw"].append(sum(r.seconds() for r in ctx.launcher.records[since:] if r.name == "occluded_rays"))
    med = {k: statistics.median(v) for k, v in t.items()}
    peak = med["peak"]

    dev = ctx.devices[0]
    print(f"device: {dev.name.strip()} ({dev.platform.name.strip()}), {dev.max_compute_units} compute units")
    print(f"float16 a*b+c peak (best of {'/'.join(map(str, chains))} chains): {peak / 1e9:.1f} GFLOP/s")
    out = {"device": dev.name.strip(), "peak_gflops": peak / 1e9, "points": P, "elements": M}
    for w in widths:
        s = med[f"w{w}"]
        pairs = P * el.n_elements / s
        gf = pairs * gather.FLOPS_PER_PAIR
        print(
            f"unoccluded gather, GATHER_W={w:2d}: {P} x {el.n_elements} pairs in {s * 1e3:.1f} ms = "
            f"{pairs / 1e9:.3f} G pairs/s = {gf / 1e9:.1f} GFLOP/s ({gather.FLOPS_PER_PAIR} flops/pair) "
            f"= {gf / peak:.2f} x peak"
        )
        out[f"w{w}"] = {"ms": s * 1e3, "gpairs_per_s": pairs / 1e9, "gflops": gf / 1e9, "of_peak": gf / peak}
    s = med["near"]
    pairs = Pn * el.n_elements / s
    print(
        f"all-Lambert (near_factor=inf), GATHER_W=8: {Pn} x {el.n_elements} pairs in {s * 1e3:.1f} ms = "
        f"{pairs / 1e9:.3f} G pairs/s ({pairs / (P * el.n_elements / med['w8']):.3f} x the point kernel's "
        f"pair rate)"
    )
    out["lambert_gpairs_per_s"] = pairs / 1e9
    sv, sf = med["vis"], med["vis_free"]
    vpairs = Pv * vel.n_elements
    print(
        f"with visibility ({args.vis_samples} ray/pair, box {args.box_k}x{args.box_k}x6 = {vel.n_elements} "
        f"elements + block, {Pv} floor receivers): {sv * 1e3:.1f} ms, {rays} rays = "
        f"{rays / sv / 1e6:.2f} Mrays/s, {vpairs / sv / 1e6:.2f} M pairs/s; unoccluded same pairs "
        f"{sf * 1e3:.2f} ms: visibility costs {sv / sf:.0f} x"
    )
    raw = nr / med["raw"]
    print(
        f"raw shadow rays on the same scene (raycast.occluded kernel, {nr} rays): {raw / 1e6:.2f} Mrays/s; "
        f"the gather's visibility runs at {rays / sv / raw:.2f} x that ray rate"
    )
    out["visibility"] = {
        "ms": sv * 1e3,
        "rays": rays,
        "mrays_per_s": rays / sv / 1e6,
        "unoccluded_ms": sf * 1e3,
        "cost_ratio": sv / sf,
        "raw_occluded_mrays_per_s": raw / 1e6,
    }
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
