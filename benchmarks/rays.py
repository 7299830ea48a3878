#!/usr/bin/env python
"""Ray-casting throughput: radiosity-cl's BVH kernels (PoCL) vs embreex, same rays, same run.

Why: every stage of the engine is bound by ray casting (form factors: incoherent cosine rays;
direct light: shadow rays; rendering: camera rays). This measures Mrays/s of the device kernels
(``kernels/raycast.cl`` -> ``bvh.h``) and of embreex (Embree 2/3 via Python, batched, split over
all cores in threads: it releases the GIL), prints both and their ratio, plus the BVH build time.

Scenes: the Cornell box (``scenes/cornell_box/scene.xml``, else the shared OBJ via trimesh) and
the bathroom (~592k triangles: ``scenes/bathroom/scene.xml``, else the shared ``scene.glb``).
Ray sets (1M rays each by default):
  camera   - pinhole rays through jittered pixel centres of the scene camera (closest hit)
  shadow   - from the camera rays' hit points to random points on the emitters (any hit, tmax)
  cosine   - from area-uniform random surface points, spawned with offset_ray, cosine-distributed
             about the geometric normal, as form factors cast them (closest hit)
Device rates come from the kernels' OpenCL profiling events (what an engine kernel would see);
"api" rates time the whole numpy-in/numpy-out call (packing and copies included). Device and
embreex runs alternate (best of --repeat each). "per CPU-s" rates divide by the process CPU time
(x cores): on a shared, loaded machine they compare the two codes more fairly than wall time.

    python benchmarks/rays.py [--rays 1000000] [--repeat 3] [--scenes cornell,bathroom] [--json out.json]
    python benchmarks/rays.py --smoke    # 4096 rays, Cornell box only, one repeat: seconds (the test suite)
    python benchmarks/rays.py --compare 1eebbd0   # this builder against another commit's (no embreex)

``--compare REV`` loads ``radiosity_cl/geometry/bvh.py`` as it is at git revision REV (its
``build``), times both builds on the same input, traces the same rays through both trees (device
kernels, interleaved) and counts the rays whose closest hits differ beyond ties (a different
triangle at a distance more than 1e-5 relative away; shared edges and overlapping coplanar
triangles are ties). It also counts node visits and packet tests per ray (kernels built with
-DBVH_STATS): the traversal work, which machine load does not change.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import importlib.util
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared"
sys.path.insert(0, str(ROOT))

# E402 is wrong here: these imports must follow the sys.path insert (the script runs from a checkout)
from radiosity_cl import Context  # noqa: E402
from radiosity_cl.device.launch import LOCAL_SIZE, padded  # noqa: E402
from radiosity_cl.geometry import bvh as bvh_mod  # noqa: E402
from radiosity_cl.geometry import raycast  # noqa: E402
from radiosity_cl.scene.scene import Scene  # noqa: E402

# {{{ scenes


def load_scene(name):
    import radiosity_cl

    xml = ROOT / "scenes" / ("cornell_box" if name == "cornell" else name) / "scene.xml"
    if xml.is_file():
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return radiosity_cl.load_file(str(xml)), str(xml.relative_to(ROOT))
    import trimesh

    src = (
        SHARED / "scenes/cornell_original/CornellBox-Original.absidx.obj"
        if name == "cornell"
        else SHARED / "scenes/bathroom/scene.glb"
    )
    sc = trimesh.load(str(src), process=False, force="scene")
    meshes = sc.dump()
    verts, faces, emit, off = [], [], [], 0
    for m in meshes:
        verts.append(np.asarray(m.vertices))
        faces.append(np.asarray(m.faces) + off)
        off += len(m.vertices)
        nm = str(m.metadata.get("name", "")).lower()
        emit.append(np.full(len(m.faces), "light" in nm and (name == "cornell" or "emitter" in nm)))
    s = Scene.from_triangles(np.concatenate(verts), np.concatenate(faces), recentre=True)
    s.__dict__["_bench_emitters"] = np.flatnonzero(np.concatenate(emit))
    return s, str(src)


def emitter_triangles(scene):
    if "_bench_emitters" in scene.__dict__:
        return scene.__dict__["_bench_emitters"]
    em = scene.tri_emission().max(axis=1) > 0
    return np.flatnonzero(em)


# }}}


# {{{ ray sets


def sample_on_triangles(scene, tris, n, rng):
    v = scene.vertices.astype(np.float64)
    t = scene.triangles[tris]
    area = 0.5 * np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), axis=1)
    pick = rng.choice(len(tris), n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    tt = t[pick]
    p = (
        (1 - s)[:, None] * v[tt[:, 0]]
        + (s * (1 - r2))[:, None] * v[tt[:, 1]]
        + (s * r2)[:, None] * v[tt[:, 2]]
    )
    ng = np.cross(v[tt[:, 1]] - v[tt[:, 0]], v[tt[:, 2]] - v[tt[:, 0]])
    ng /= np.linalg.norm(ng, axis=1, keepdims=True)
    return p, ng, tris[pick]


def cosine_about(n, rng):
    m = len(n)
    r1, r2 = rng.random(m), rng.random(m)
    phi = 2 * np.pi * r1
    x, y, z = np.sqrt(r2) * np.cos(phi), np.sqrt(r2) * np.sin(phi), np.sqrt(1 - r2)
    a = np.where(np.abs(n[:, :1]) > 0.9, np.array([[0.0, 1, 0]]), np.array([[1.0, 0, 0]]))
    t = np.cross(n, a)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    b = np.cross(n, t)
    return x[:, None] * t + y[:, None] * b + z[:, None] * n


def make_rays(ctx, scene, n, rng):
    valid = np.flatnonzero(scene.tri_areas() > 0)
    cam = scene.camera
    if cam is not None:
        side = int(np.sqrt(n))
        px = (np.arange(n) % side + rng.random(n)) * cam.width / side
        py = (np.arange(n) // side % side + rng.random(n)) * cam.height / side
        o, d = cam.generate_ray(px, py)
        o = np.broadcast_to(o, d.shape)
    else:  # look at the scene from the front
        lo, hi = scene.bounds()
        c = (lo + hi) / 2
        o = np.broadcast_to(c + np.array([0, 0, 2.5 * (hi - lo).max()]), (n, 3))
        tgt = c + (rng.random((n, 3)) - 0.5) * (hi - lo)
        d = tgt - o
        d /= np.linalg.norm(d, axis=1, keepdims=True)
    camera = (o.astype(np.float32), d.astype(np.float32))
    hit = raycast.intersect(ctx, scene, *camera, frame="render")  # rays from generate_ray, scene.vertices
    # shadow rays from camera hits to the emitters (or to random surface points when there are none)
    h = hit["prim"] >= 0
    idx = np.flatnonzero(h)  # in pixel order, as a renderer casts them
    idx = idx[np.arange(n) % len(idx)]
    p = camera[0][idx].astype(np.float64) + camera[1][idx] * hit["t"][idx, None]
    ng = scene.tri_normals()[hit["prim"][idx]].astype(np.float64)
    ng = np.where(((ng * camera[1][idx]).sum(1) > 0)[:, None], -ng, ng)  # towards the camera side
    so = raycast.offset_points(ctx, p.astype(np.float32), ng.astype(np.float32))
    em = emitter_triangles(scene)
    tp, _, _ = sample_on_triangles(scene, em if len(em) else valid, n, rng)
    sd = (tp - so).astype(np.float32)
    shadow = (so, sd, np.full(n, 1 - 1e-3, np.float32))
    # cosine rays from surface points
    cp, cn, _ = sample_on_triangles(scene, valid, n, rng)
    co = raycast.offset_points(ctx, cp.astype(np.float32), cn.astype(np.float32))
    cd = cosine_about(cn, rng).astype(np.float32)
    return {"camera": camera, "shadow": shadow, "cosine": (co, cd)}


# }}}


# {{{ runners


def reference_builder(rev):
    """``radiosity_cl.geometry.bvh`` as it is at git revision *rev*, imported as a sibling
    module (its relative imports resolve in this checkout)."""
    src = subprocess.run(
        ["git", "-C", str(ROOT), "show", f"{rev}:radiosity_cl/geometry/bvh.py"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    name = "radiosity_cl.geometry._bvh_ref"
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bvh_ref.py"
        path.write_text(src)
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod  # dataclasses look their module up while the file executes
        spec.loader.exec_module(mod)
    return mod


def use_tree(scene, wide):
    """Make *wide* the scene's host BVH (device_bvh uploads it on first use)."""
    key = (id(scene.vertices), id(scene.triangles), id(scene.vertices_close), len(scene.triangles))
    raycast._HOST_BVH.set(scene, (key, wide))


class DeviceRays:
    """One ray set uploaded once; launches the raycast kernel directly (kernel time only).
    ``stats=True``: the kernels built with -DBVH_STATS, whose hits carry node visits (u) and
    packet tests (v) per ray (see :meth:`counts`)."""

    def __init__(self, ctx, scene, rays, kind, stats=False):
        import pyopencl as cl

        self.ctx, self.n = ctx, len(rays[0])
        self.name = "occluded_rays" if kind == "shadow" else "intersect_rays"
        if stats and kind == "shadow":
            self.name = "occluded_stats"
        ro, rd = raycast._pack_rays(rays[0], rays[1], rays[2] if kind == "shadow" else None, None)
        mf = cl.mem_flags
        self.bufs = (
            cl.Buffer(ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=ro),
            cl.Buffer(ctx.cl, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=rd),
            cl.Buffer(ctx.cl, mf.WRITE_ONLY, self.n * 16),
        )
        defines = {"BVH_STATS": 1} if stats else None
        self.kernel = ctx.kernel(ctx.program("raycast.cl", scene=scene, defines=defines), self.name)
        self.args = raycast.device_bvh(ctx, scene).args

    def run(self):
        """(kernel seconds from the profiling event, process CPU seconds)."""
        c0 = time.process_time()
        ev = self.ctx.launch(
            self.name,
            self.kernel,
            (padded(self.n),),
            (LOCAL_SIZE,),
            *self.args,
            *self.bufs,
            np.int32(self.n),
            rays=self.n,
        )
        ev.wait()
        return (ev.profile.end - ev.profile.start) * 1e-9, time.process_time() - c0

    def counts(self):
        """Mean node visits and packet tests per ray (a -DBVH_STATS instance, after run())."""
        import pyopencl as cl

        from radiosity_cl.device import layout

        h = np.empty(self.n, layout.HIT)
        cl.enqueue_copy(self.ctx.queue, h, self.bufs[2])
        return float(h["u"].mean()), float(h["v"].mean())


def run_api(ctx, scene, rays, kind):
    t0 = time.perf_counter()
    if kind == "shadow":
        raycast.occluded(ctx, scene, rays[0], rays[1], rays[2], frame="render")
    else:
        raycast.intersect(ctx, scene, rays[0], rays[1], frame="render")
    return time.perf_counter() - t0


def embree_scene(scene):
    from embreex import mesh_construction, rtcore_scene

    es = rtcore_scene.EmbreeScene()
    mesh_construction.TriangleMesh(es, scene.vertices.astype(np.float32), scene.triangles.astype(np.int32))
    return es


def run_embree(es, rays, kind, pool, threads):
    n = len(rays[0])
    bounds = np.linspace(0, n, threads * 4 + 1).astype(int)

    def work(i):
        s, e = bounds[i], bounds[i + 1]
        if kind == "shadow":
            return es.run(rays[0][s:e], rays[1][s:e], dists=rays[2][s:e].copy(), query="OCCLUDED")
        return es.run(rays[0][s:e], rays[1][s:e], output=True)

    t0, c0 = time.perf_counter(), time.process_time()
    list(pool.map(work, range(len(bounds) - 1)))
    return time.perf_counter() - t0, time.process_time() - c0


# }}}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rays", type=int, default=1 << 20)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--scenes", default="cornell,bathroom")
    ap.add_argument("--device", default=None)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--json", default=None)
    ap.add_argument("--compare", default=None, metavar="REV", help="also build and trace REV's BVH builder")
    ap.add_argument("--markdown", action="store_true", help="also print the results as a Markdown table")
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="tiny run (4096 rays, Cornell box, one repeat) that checks the script still works",
    )
    args = ap.parse_args(argv)
    if args.smoke:
        args.rays, args.repeat, args.scenes = 4096, 1, "cornell"
    rng = np.random.default_rng(1)
    ctx = Context(args.device)
    dev = ctx.devices[0]
    info = dict(
        date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        machine=platform.processor() or platform.machine(),
        cpu=_cpu_name(),
        cores=os.cpu_count(),
        device=f"{dev.platform.name} / {dev.name.strip()}",
        rays=args.rays,
        repeat=args.repeat,
        threads=args.threads,
    )
    print(
        f"# rays benchmark {info['date']}: {info['cpu']} ({info['cores']} cores), device {info['device']}, "
        f"{args.rays} rays per set, best of {args.repeat}, embreex on {args.threads} threads"
    )
    results = []
    pool = cf.ThreadPoolExecutor(args.threads)
    ref = reference_builder(args.compare) if args.compare else None
    for name in args.scenes.split(","):
        t0 = time.perf_counter()
        scene, src = load_scene(name)
        t_load = time.perf_counter() - t0
        if ref is not None:
            results += compare_trees(ctx, scene, name, ref, args, rng)
            continue
        wide = bvh_mod.build(scene.vertices, scene.triangles, scene.vertices_close)  # timed build
        t0 = time.perf_counter()
        es = embree_scene(scene)
        es.run(np.zeros((1, 3), np.float32), np.ones((1, 3), np.float32))  # embree builds lazily
        t_embree_build = time.perf_counter() - t0
        dbvh = raycast.device_bvh(ctx, scene)
        print(f"\n## {name}: {len(scene.triangles)} triangles from {src} (load {t_load:.2f} s)")
        print(
            f"BVH build {wide.build_seconds:.2f} s ({len(wide.nodes)} wide nodes, "
            f"{len(wide.packets)} packets, depth {wide.depth}, {dbvh.nbytes / 2**20:.1f} MiB); "
            f"embreex build {t_embree_build:.2f} s"
        )
        rays = make_rays(ctx, scene, args.rays, rng)
        print(
            f"{'rays':<8} {'PoCL Mrays/s':>12} {'embreex':>8} {'ratio':>6} | "
            f"{'per CPU-s: PoCL':>15} {'embreex':>8} {'ratio':>6} | {'api':>6}"
        )
        for kind in ("camera", "shadow", "cosine"):
            r = rays[kind]
            dr = DeviceRays(ctx, scene, r, kind)
            dr.run()  # warm-up (program build, first touch)
            run_embree(es, r, kind, pool, args.threads)
            dev, emb = [], []
            for _ in range(args.repeat):  # interleaved, so both see the same machine load
                dev.append(dr.run())
                emb.append(run_embree(es, r, kind, pool, args.threads))
            api_s = min(run_api(ctx, scene, r, kind) for _ in range(2))
            n = len(r[0])
            ncpu = os.cpu_count()
            row = dict(
                scene=name,
                triangles=int(len(scene.triangles)),
                rays=kind,
                n=n,
                device_mrays=n / min(d[0] for d in dev) / 1e6,
                embreex_mrays=n / min(e[0] for e in emb) / 1e6,
                device_mrays_per_cpu=ncpu * n / min(d[1] for d in dev) / 1e6,
                embreex_mrays_per_cpu=ncpu * n / min(e[1] for e in emb) / 1e6,
                api_mrays=n / api_s / 1e6,
                bvh_build_s=wide.build_seconds,
                embreex_build_s=t_embree_build,
                load_avg=os.getloadavg()[0],
            )
            row["ratio"] = row["device_mrays"] / row["embreex_mrays"]
            row["ratio_per_cpu"] = row["device_mrays_per_cpu"] / row["embreex_mrays_per_cpu"]
            results.append(row)
            print(
                f"{kind:<8} {row['device_mrays']:>12.2f} {row['embreex_mrays']:>8.2f} "
                f"{row['ratio']:>5.2f}x | {row['device_mrays_per_cpu']:>15.2f} "
                f"{row['embreex_mrays_per_cpu']:>8.2f} {row['ratio_per_cpu']:>5.2f}x | "
                f"{row['api_mrays']:>6.2f}   (load {row['load_avg']:.1f})",
                flush=True,
            )
    if args.json:
        Path(args.json).write_text(json.dumps(dict(info=info, results=results), indent=1))
    if args.markdown and not args.compare:
        print()
        print(markdown_table(info, results))
    return 0


def compare_trees(ctx, scene, name, ref, args, rng):
    """Build times of both builders (alternating, best of --repeat) and Mrays/s of both trees
    on the same rays; closest hits compared ray by ray."""
    build = {"new": bvh_mod.build, "ref": ref.build}
    times = {k: [] for k in build}
    trees = {}
    geo = (scene.vertices, scene.triangles, scene.vertices_close)
    for _ in range(args.repeat):
        for k, f in build.items():
            t0 = time.perf_counter()
            trees[k] = f(*geo, node_dtype=raycast.BVH_NODE8)
            times[k].append(time.perf_counter() - t0)
    load = os.getloadavg()[0]
    print(f"\n## {name}: {len(scene.triangles)} triangles")
    for k in build:
        w = trees[k]
        print(
            f"{k}: build {min(times[k]):.2f} s (best of {args.repeat}; all "
            f"{', '.join(f'{t:.2f}' for t in times[k])}), "
            f"SAH {bvh_mod.sah_cost(w.binary):.2f}, {len(w.nodes)} wide nodes, {len(w.packets)} packets, "
            f"depth {w.depth}, load {load:.1f}"
        )
    print(f"build speed-up {min(times['ref']) / min(times['new']):.2f}x")
    use_tree(scene, trees["ref"])
    rays = make_rays(ctx, scene, args.rays, rng)
    rows = []
    for kind in ("camera", "shadow", "cosine"):
        r = rays[kind]
        runners, hits = {}, {}
        for k in build:
            use_tree(scene, trees[k])
            runners[k] = DeviceRays(ctx, scene, r, kind)
            runners[k].run()  # warm-up
            if kind == "shadow":
                hits[k] = raycast.occluded(ctx, scene, r[0], r[1], r[2], frame="render")
            else:
                hits[k] = raycast.intersect(ctx, scene, r[0], r[1], frame="render")
        visits = {}
        for k in build:  # traversal work per ray: the same on a loaded machine as on a quiet one
            use_tree(scene, trees[k])
            st = DeviceRays(ctx, scene, r, kind, stats=True)
            st.run()
            visits[k] = st.counts()
        best = {k: [] for k in build}
        for _ in range(args.repeat):  # interleaved, so both trees see the same machine load
            for k in build:
                best[k].append(runners[k].run()[0])
        if kind == "shadow":
            differ = int((hits["new"] != hits["ref"]).sum())
        else:
            a, b = hits["new"], hits["ref"]
            # ties: shared edges, and overlapping coplanar triangles, whose float32 watertight
            # distances differ in the last bits (the bathroom has some: 1e-6 apart)
            tie = np.isclose(a["t"], b["t"], rtol=1e-5, atol=0) | ((a["prim"] < 0) & (b["prim"] < 0))
            differ = int(((a["prim"] != b["prim"]) & ~tie).sum())
            ties = int(((a["prim"] != b["prim"]) & tie).sum())
        n = len(r[0])
        row = dict(
            scene=name,
            rays=kind,
            n=n,
            new_mrays=n / min(best["new"]) / 1e6,
            ref_mrays=n / min(best["ref"]) / 1e6,
            new_build_s=min(times["new"]),
            ref_build_s=min(times["ref"]),
            hits_differ=differ,
            new_nodes_per_ray=visits["new"][0],
            new_packets_per_ray=visits["new"][1],
            ref_nodes_per_ray=visits["ref"][0],
            ref_packets_per_ray=visits["ref"][1],
            load_avg=os.getloadavg()[0],
        )
        rows.append(row)
        print(
            f"{kind:<8} Mrays/s new {row['new_mrays']:.3f} ref {row['ref_mrays']:.3f} "
            f"(new/ref {row['new_mrays'] / row['ref_mrays']:.3f}); per ray nodes/packets "
            f"new {visits['new'][0]:.2f}/{visits['new'][1]:.2f} "
            f"ref {visits['ref'][0]:.2f}/{visits['ref'][1]:.2f}; "
            f"hits differ {differ}"
            + ("" if kind == "shadow" else f", ties {ties}")
            + f" (load {row['load_avg']:.1f})",
            flush=True,
        )
    use_tree(scene, trees["new"])
    return rows


def markdown_table(info, results):
    lines = [
        f"{info['date']}, {info['cpu']} ({info['cores']} cores), {info['device']}, "
        f"{info['rays']} rays per set, best of {info['repeat']}, embreex on {info['threads']} threads.",
        "",
        "| scene | triangles | BVH build s (embreex) | rays | PoCL Mrays/s | embreex Mrays/s | ratio "
        "| per CPU-s: PoCL | embreex | ratio | load avg |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        lines.append(
            f"| {r['scene']} | {r['triangles']:,} | {r['bvh_build_s']:.2f} ({r['embreex_build_s']:.2f}) "
            f"| {r['rays']} | {r['device_mrays']:.2f} | {r['embreex_mrays']:.2f} | **{r['ratio']:.2f}x** "
            f"| {r['device_mrays_per_cpu']:.2f} | {r['embreex_mrays_per_cpu']:.2f} "
            f"| **{r['ratio_per_cpu']:.2f}x** | {r['load_avg']:.1f} |"
        )
    return "\n".join(lines)


def _cpu_name():
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


if __name__ == "__main__":
    sys.exit(main())
