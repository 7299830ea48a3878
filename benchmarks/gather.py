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
     (``raycast.occluded``, same number of rays) for scale;
  4. the lightcut (radiosity_cl/render/lightcut.py) on the same box: kernel time, rays, average cut
     size and its error against the full gather (same seed) at each threshold, one point per cut and
     16 points (4 x 4 neighbours on the floor) sharing one;
  5. with --renders: whole renders of the Cornell box (64 x 64, against the committed Mitsuba
     reference): CPU time (the fastest of 3 interleaved rounds) and relMSE of two-pass, of reichert
     with the full gather and with the lightcut at several spp, and each reichert row's CPU time over
     two-pass's at the same relMSE (two-pass's interpolated log-log in relMSE between its spp
     levels), all in one run.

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
    ap.add_argument("--renders", action="store_true", help="section 5: whole renders of the Cornell box")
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
    out["lightcut"] = lightcut_section(ctx, vsol, xv, nv, args, rng)
    if args.renders:
        out["renders"] = render_section(ctx, smoke=args.smoke)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
    return 0


def lightcut_section(ctx, vsol, xv, nv, args, rng):
    """Section 4: lightcut against the full gather on the visibility box."""
    from radiosity_cl.render import lightcut

    S = args.vis_samples
    full = gather.gather_indirect(ctx, vsol, xv, nv, seed=3, visibility_samples=S).mean(1)
    t_full = [r.seconds() for r in ctx.launcher.records if r.name == "gather_visible"][-1]
    rays_full = ctx.launcher.records[-1].rays
    # neighbours on the floor share a cut: cells of a 16 x 16 grid (16 points a cell at the default
    # 4096 points)
    cell = np.floor((xv[:, :2] + 1) / 2 * 16).astype(int)
    groups = cell[:, 1] * 16 + cell[:, 0]
    rows = []
    for thr in (0.02, 0.05):
        for name, grp in (("1 point a cut", None), ("shared by a cell", groups)):
            lightcut.gather_lightcut(ctx, vsol, xv[:64], nv[:64], seed=3, visibility_samples=S, threshold=thr)
            since = len(ctx.launcher.records)
            H, st = lightcut.gather_lightcut(
                ctx, vsol, xv, nv, seed=3, visibility_samples=S, threshold=thr, groups=grp
            )
            sec = sum(r.seconds() for r in ctx.launcher.records[since:] if r.name == "lightcut gather")
            lit = full > 1e-3 * np.median(full)  # points that receive nothing have no relative error
            rel = np.abs(H.mean(1) - full)[lit] / full[lit]
            row = dict(
                threshold=thr,
                sharing=name,
                ms=sec * 1e3,
                speedup=t_full / sec,
                rays=st["rays"],
                cut_mean=st["cut_mean"],
                group_mean=st["group_mean"],
                rel_err_median=float(np.median(rel)),
                rel_err_q99=float(np.quantile(rel, 0.99)),
                mean_bias=float(H.mean(1).mean() / full.mean() - 1),
            )
            rows.append(row)
            print(
                f"lightcut threshold {thr} ({name}, {row['group_mean']:.1f} points a cut): "
                f"{row['ms']:.1f} ms = {row['speedup']:.1f}x faster than the full gather "
                f"({t_full * 1e3:.1f} ms), rays {st['rays']} vs {rays_full}, cut {st['cut_mean']:.0f} of "
                f"{vsol.mesh.n_elements} elements; |error| median {row['rel_err_median']:.4f}, "
                f"99% {row['rel_err_q99']:.4f}, image-mean bias {row['mean_bias']:+.4f}"
            )
    return rows


def render_section(ctx, smoke=False):
    """Section 5: whole renders, time against relMSE, one run."""
    import time

    import radiosity_cl as rc
    from radiosity_cl.bench.metrics import relmse
    from radiosity_cl.render import api
    from radiosity_cl.render.film import read_exr

    scene = rc.load_file(ROOT / "scenes" / "cornell_box" / "scene.xml")
    ref = read_exr(ROOT / "tests" / "data" / "references" / "cornell_box_64_full.exr")[0][..., :3]
    size = 16 if smoke else 64
    if smoke:
        ref = ref[::4, ::4]
    sol = ctx.solve(scene, seed=1)
    plan = [("two-pass", s, None) for s in ((4,) if smoke else (4, 16, 64, 256))]
    plan += [("reichert", 1 if smoke else 4, "full")]
    plan += [("reichert", s, 0.02) for s in ((1,) if smoke else (4, 16, 64))]
    plan += [("reichert", s, 0.05) for s in (() if smoke else (16, 64))]
    rows = []
    for method, spp, thr in plan:
        kw = {} if method != "reichert" else {"lightcut_threshold": None if thr == "full" else thr}
        api.render(ctx, scene, method=method, solution=sol, spp=spp, width=size, height=size, seed=99, **kw)
        rows.append(dict(method=method, spp=spp, gather=thr, seconds=np.inf, cpu_seconds=np.inf, kw=kw))
    # interleaved rounds, each row's fastest: a shared machine slows every row alike. CPU time is the
    # process's (the device's worker threads included), what the ratios use; wall time is printed too
    for _ in range(1 if smoke else 3):
        for r in rows:
            t0, c0 = time.perf_counter(), time.process_time()
            img, aux = api.render(
                ctx,
                scene,
                method=r["method"],
                solution=sol,
                spp=r["spp"],
                width=size,
                height=size,
                seed=7,
                info=True,
                **r["kw"],
            )
            r["seconds"] = min(r["seconds"], time.perf_counter() - t0)
            r["cpu_seconds"] = min(r["cpu_seconds"], time.process_time() - c0)
            r.update(relmse=relmse(img, ref), cut=aux["_info"].gather or {})
    tp = sorted((r["relmse"], r["cpu_seconds"]) for r in rows if r["method"] == "two-pass")
    for r in rows:
        del r["kw"]
        ratio = None
        if r["method"] == "reichert" and len(tp) > 1:  # two-pass's CPU time at this relMSE, log-log
            e, t = np.log([x[0] for x in tp]), np.log([x[1] for x in tp])
            t_eq = float(np.exp(np.interp(np.log(r["relmse"]), e, t)))  # clamped outside its range
            ratio = r["cpu_seconds"] / t_eq
        r["x_two_pass_at_equal_relmse"] = ratio
        cut = r["cut"]
        extra = (
            f", cut {cut['cut_mean']:.0f}, {cut['points'] / max(cut['cuts'], 1):.0f} points a cut, "
            f"{cut['rays'] / size**2:.0f} gather rays a pixel"
            if cut.get("cuts")
            else ""
        )
        rs = f", {ratio:.1f}x two-pass's CPU time at equal relMSE" if ratio else ""
        print(
            f"render cornell_box {size}x{size} {r['method']} {r['spp']} spp"
            f"{'' if r['gather'] is None else ' gather ' + str(r['gather'])}: {r['cpu_seconds']:.2f} s CPU "
            f"({r['seconds']:.2f} s wall), relMSE {r['relmse']:.5f}{rs}{extra}"
        )
    return rows


if __name__ == "__main__":
    sys.exit(main())
