#!/usr/bin/env python
"""The device pool (radiosity_cl/device/pool.py): one render and one radiosity pass on one device
against all of them, printed with the ratio, the per-device figures and the consistency report.

Why: the pool's goal is a speed-up, e.g. two 1-core sub-devices at least 1.8x one 1-core
sub-device (``cpu:split=2``). With PoCL that needs worker processes (mode ``processes``: one per
sub-device, pinned to its core, ``POCL_MAX_PTHREAD_COUNT`` = its compute units): in one process every
sub-device's kernels run on PoCL's one thread pool of the whole CPU, so mode ``threads`` shows
what that gives (about 1x on a CPU; the mode for a GPU beside the CPU). Each configuration is a
pool over the same context: "1 device" holds only its first device, "N devices" all of them; both
are started and warmed up (worker start-up, program builds, uploads) before the timed runs, which
interleave the configurations (a loaded machine slows both alike) and report medians. The load
average (``os.getloadavg``) is printed before and after, and the scheduler's ceiling: how much
more work N CPU-bound processes of this session do than one, measured in the same run. Linux's
autogroup scheduling gives every session its fair share of the CPUs however many processes it
runs, so on a machine that other sessions keep busy the ceiling falls towards 1 and bounds every
speed-up below: compare the speed-ups with it.

What is timed (wall seconds; in mode processes also the CPU seconds of this process and of each
worker during the call, from /proc: the work's split and its serial host part, which a loaded
machine does not inflate the way it inflates wall time):
  - render: ``Context.render`` of the scene with a given radiosity solution (two-pass);
  - radiosity pass: ``Context.solve(solver=S)`` for each S of ``--solvers`` (default jacobi and
    stochastic) with the element mesh given (meshing is host work that the pool does not split,
    measured apart once). jacobi: the stored-F pass, whose form factors the pool cuts into element
    ranges (pilot, form factors, reciprocity, Jacobi, error estimates, gathers), and inside it the
    ray tracing (pilot + form-factor trace wall time); stochastic: each round of shots (an
    incremental shot, or a regular iteration's two) cut into one piece per device (two where a
    round is large, radiosity/pooled.py ``round_pieces``). The solutions of 1 and N devices are
    compared bit for bit.
Then the images of the configurations are compared bit for bit, and the consistency report
renders the same image on each device alone (largest per-pixel difference and where).

    python benchmarks/devices.py [--scene S] [--width 128] [--height 128] [--spp 16]
        [--elements 1000] [--repeat 3] [--modes processes,threads] [--device cpu:split=2] [--json F]
    python benchmarks/devices.py --smoke   # tiny sizes, threads only: seconds (the test suite)
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from radiosity_cl import Context  # noqa: E402
from radiosity_cl.device import pool as P  # noqa: E402
from radiosity_cl.geometry.elements import build_elements  # noqa: E402
from radiosity_cl.render import tiles  # noqa: E402
from radiosity_cl.scene.loader import load_file  # noqa: E402


def _load():
    return [round(x, 2) for x in os.getloadavg()]


def _cpu_seconds(pid):
    """User + system CPU seconds of process *pid* so far (Linux /proc), None where unreadable."""
    try:
        f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def _timed(fn, pids=()):
    """(wall seconds, result, CPU seconds of this process, of each pid) of fn()."""
    c0 = time.process_time()
    w0 = [_cpu_seconds(p) for p in pids]
    t0 = time.perf_counter()
    out = fn()
    wall = time.perf_counter() - t0
    w1 = [_cpu_seconds(p) for p in pids]
    workers = [None if a is None or b is None else b - a for a, b in zip(w0, w1)]
    return wall, out, time.process_time() - c0, workers


def _burn(seconds, q):
    t = time.perf_counter()
    n = 0
    while time.perf_counter() - t < seconds:
        n += 1
    q.put(n)


def scheduler_ceiling(n: int, seconds: float) -> float:
    """Work done per second by *n* CPU-bound processes of this session over that of one: what the
    machine gives this session for n-way parallel work now. On a shared Linux machine with
    autogroup scheduling every session gets its fair share of the CPUs however many processes it
    runs, so with other sessions busy this ceiling falls towards 1 (and no pool can beat it)."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    rates = []
    for k in (1, n):
        q = ctx.Queue()
        procs = [ctx.Process(target=_burn, args=(seconds, q)) for _ in range(k)]
        for p in procs:
            p.start()
        total = sum(q.get() for _ in procs)
        for p in procs:
            p.join()
        rates.append(total)
    return rates[1] / rates[0]


def run_mode(ctx, scene, mesh, mode, args, log):
    n = len(ctx.devices)
    pools = {1: P.DevicePool(ctx, mode=mode, devices=[0]), n: P.DevicePool(ctx, mode=mode)}
    pids = {k: [f.result()[0] for f in p.start()] for k, p in pools.items()}
    rkw = dict(width=args.width, height=args.height, spp=args.spp, seed=args.seed)
    sol = None
    passes = [("solve" if sv == "jacobi" else f"solve_{sv}", sv) for sv in args.solvers]
    images, times = {}, {k: dict(render=[], trace=[]) | {w: [] for w, _ in passes} for k in pools}
    # (this process, the workers) CPU seconds
    cpu = {k: dict(render=[]) | {w: [] for w, _ in passes} for k in pools}
    solutions = {}  # per solver: the solutions of 1 and n devices, compared bit for bit
    figures = {}
    try:
        for rep in range(args.repeat + 1):  # round 0 warms up (builds, uploads), untimed
            for k, p in pools.items():
                P.attach(ctx, p, close_old=False)
                figures.setdefault(k, {})
                said = []
                for what, solver in passes:
                    p.reset_figures()
                    ts, s, cs, ws = _timed(
                        lambda sv=solver: ctx.solve(scene, mesh=mesh, seed=args.seed, solver=sv), pids[k]
                    )
                    solutions.setdefault(solver, {}).setdefault(k, s)
                    if sol is None:
                        sol = s
                    figures[k]["radiosity" if solver == "jacobi" else f"radiosity_{solver}"] = s.stats.get(
                        "devices"
                    )
                    if rep:
                        times[k][what].append(ts)
                        cpu[k][what].append((cs, ws))
                        if solver == "jacobi":
                            tm = s.stats["timings"]
                            times[k]["trace"].append(tm["form_factor_trace"] + tm.get("pilot", 0.0))
                    said.append(f"radiosity pass ({solver}) {ts:.3f} s")
                p.reset_figures()
                tr, (img, _), cr, wr = _timed(lambda s=sol: ctx.render(scene, solution=s, **rkw), pids[k])
                figures[k]["render"] = p.figures()
                images.setdefault(k, img)
                if rep:
                    times[k]["render"].append(tr)
                    cpu[k]["render"].append((cr, wr))
                    log(f"  {mode} {k} device(s) round {rep}: render {tr:.3f} s, {', '.join(said)}")
    finally:
        P.attach(ctx, None, close_old=False)
        for p in pools.values():
            p.close()
    med = {k: {w: statistics.median(v) for w, v in t.items()} for k, t in times.items()}
    out = dict(mode=mode, devices=n, seconds=med, figures=figures, cpu_seconds=cpu)
    for w in med[1]:
        out[f"{w}_speedup_ratio"] = med[1][w] / med[n][w] if med[n][w] > 0 else None
    out["images_identical"] = bool(images[1].tobytes() == images[n].tobytes())
    out["solutions_identical"] = {
        sv: all(np.array_equal(getattr(ss[1], a), getattr(ss[n], a)) for a in ("B", "H_direct", "H_indirect"))
        for sv, ss in solutions.items()
    }
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default=str(ROOT / "scenes" / "cornell_box" / "scene.xml"))
    ap.add_argument("--width", type=int, default=128)
    ap.add_argument("--height", type=int, default=128)
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--elements", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--modes", default="processes,threads")
    ap.add_argument("--device", default=None, help="the pool's devices (default cpu:split=<compute units>)")
    ap.add_argument(
        "--solvers", default="jacobi,stochastic", help="the radiosity passes timed (comma-separated)"
    )
    ap.add_argument("--json", default=None)
    ap.add_argument("--smoke", action="store_true", help="tiny sizes, threads only, one repeat")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    args.solvers = [x.strip() for x in args.solvers.split(",") if x.strip()]
    if args.smoke:
        args.width, args.height, args.spp, args.elements, args.repeat = 32, 24, 2, 150, 1
        args.modes = "threads"

    def log(msg):
        if not args.quiet:
            print(msg, file=sys.stderr, flush=True)

    spec = args.device
    if spec is None:
        cu = int(Context("cpu").devices[0].max_compute_units)
        spec = f"cpu:split={max(cu, 2)}" if cu >= 2 else "cpu"
    ctx = Context(spec)
    if len(ctx.devices) < 2:  # one device named (the bench passes its --device): split it
        cu = int(ctx.devices[0].max_compute_units)
        if cu < 2:
            print(f"{spec}: one device of one compute unit, nothing to pool", file=sys.stderr)
            return 2
        spec = f"{spec}:split={cu}"
        ctx = Context(spec)
    scene = load_file(args.scene)
    t_mesh, mesh, _, _ = _timed(lambda: build_elements(scene, elements=args.elements))
    load_before = _load()
    print(
        f"{Path(args.scene).parent.name} {args.width}x{args.height} {args.spp} spp, "
        f"{mesh.n_elements} elements, "
        f"devices {spec} ({len(ctx.devices)} x {ctx.devices[0].name.strip()}, "
        f"{ctx.devices[0].max_compute_units} CU each); load average {load_before}; "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
    )
    print(f"meshing (host, not pooled): {t_mesh:.3f} s")
    ceiling = scheduler_ceiling(len(ctx.devices), 0.5 if args.smoke else 3.0)
    print(
        f"scheduler ceiling: {len(ctx.devices)} busy processes do {ceiling:.2f}x the work of one "
        f"(a perfectly parallel job's speed-up on this machine now)"
    )
    results = []
    for mode in [m.strip() for m in args.modes.split(",") if m.strip()]:
        r = run_mode(ctx, scene, mesh, mode, args, log)
        results.append(r)
        n = r["devices"]
        s1, sn = r["seconds"][1], r["seconds"][n]
        rows = [("render", "render")]
        rows += [(f"radiosity {sv}", "solve" if sv == "jacobi" else f"solve_{sv}") for sv in args.solvers]
        if "jacobi" in args.solvers:
            rows.append(("jacobi's tracing", "trace"))
        for what, key in rows:
            print(
                f"{mode:<9} {what:<20} 1 device {s1[key]:7.3f} s, {n} devices {sn[key]:7.3f} s: "
                f"speed-up {r[f'{key}_speedup_ratio']:.2f}x"
            )
        if mode == "processes":  # CPU seconds per call: the load does not inflate these
            for key in [k for _, k in rows if k != "trace"]:
                for k in (1, n):
                    calls = r["cpu_seconds"][k][key]
                    main_s = statistics.median(c for c, _ in calls)
                    per = [statistics.median(w[i] or 0.0 for _, w in calls) for i in range(k)]
                    print(
                        f"{mode:<9} {key:<16} {k} device(s) CPU seconds: this process {main_s:.3f}, "
                        f"workers {', '.join(f'{x:.3f}' for x in per)}"
                    )
        same = "yes" if r["images_identical"] else "NO"
        print(f"{mode:<9} images of 1 and {n} devices bit-identical: {same}")
        for sv, ok in r["solutions_identical"].items():
            print(f"{mode:<9} {sv} solutions of 1 and {n} devices bit-identical: {'yes' if ok else 'NO'}")
        for what in ["render"] + [
            f"radiosity_{sv}" if sv != "jacobi" else "radiosity" for sv in args.solvers
        ]:
            figs = r["figures"][n].get(what)
            if figs:
                print(f"{mode} {n} devices, {what}:")
                print(P.format_figures(figs))
    cons = tiles.consistency_report(
        ctx,
        scene,
        mode="threads",
        width=args.width,
        height=args.height,
        spp=args.spp,
        seed=args.seed,
        solution=ctx.solve(scene, mesh=mesh, seed=args.seed, solver="jacobi"),
    )
    print("consistency (the same render on each device alone, against the first):")
    print(tiles.format_consistency(cons))
    load_after = _load()
    print(f"load average after: {load_after}")
    doc = dict(
        scene=str(args.scene),
        width=args.width,
        height=args.height,
        spp=args.spp,
        elements=mesh.n_elements,
        device_spec=spec,
        device=ctx.devices[0].name.strip(),
        date=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        load_before=load_before,
        load_after=load_after,
        meshing_seconds=t_mesh,
        scheduler_ceiling=ceiling,
        modes=results,
        consistency=cons,
    )
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
