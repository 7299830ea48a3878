#!/usr/bin/env python
"""A render over a Dask cluster (radiosity_cl/cluster.py): a two-worker ``LocalCluster`` against
one worker, each worker pinned to one core with one PoCL thread, Dask's housekeeping light by default
(``LIGHT_HOUSEKEEPING``; ``--housekeeping default`` for Dask's own settings).

Why: the goal of issue 18 is at least 1.6x for two workers on a 512x512 render of the office. The
radiosity pass runs on the client (as with ``render --scheduler``), once, and is given to every
render, so only the render's passes are timed. The timed renders reuse their ClusterPool, whose
workers keep the scene data (scene, BVH, radiosity values: radiosity_cl/cluster.py) from the
warm-up: each sends only its camera part. Each is followed by one with a new ClusterPool, which
sends the scene data first (a first render of the scene), timed and reported apart. CPU seconds of
the client and of each worker per render are printed beside the wall times (a loaded machine
inflates wall time, not these). Both clusters are started and
warmed up (program builds on every worker) before the timed runs, which interleave the
configurations (a loaded machine slows both alike) and report medians. The load average and the
scheduler's ceiling (benchmarks/devices.py: how much more work two CPU-bound processes of this
session do than one) are printed: on a machine other sessions keep busy, the ceiling bounds the
speed-up.

    python benchmarks/cluster.py [--scene scenes/office/scene.xml] [--size 512] [--spp 4]
        [--elements 2000] [--repeat 2] [--json F]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from devices import scheduler_ceiling  # noqa: E402


def _pin(dask_worker):
    """Every thread of this worker process on one core (its name's), so the PoCL threads it starts
    later inherit the affinity."""
    ncpu = sorted(os.sched_getaffinity(0))
    core = ncpu[int(dask_worker.name) % len(ncpu)]
    for tid in os.listdir("/proc/self/task"):
        try:
            os.sched_setaffinity(int(tid), {core})
        except OSError:
            pass
    return core


def _cpu():
    """This (worker) process's CPU seconds so far."""
    return time.process_time()


#: Dask's housekeeping made lighter (``--housekeeping light``, the default here): the event-loop
#: health check every 1 s instead of 20 ms, the system monitor every 2 s instead of 0.5 s, no
#: statistical profiling of the worker threads (every 10 ms by default) and no GIL monitor. Idle,
#: Dask's defaults cost the scheduler (in this process) 7.5-8% of a core and each worker 5% of
#: its own pinned core; these 2.4% and 1% (10 s idle, measured at load 7-9 on 2 cores). On a
#: machine whose cores the workers fill, that housekeeping is taken from the render.
LIGHT_HOUSEKEEPING = {
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.admin.system-monitor.gil.enabled": False,
    "distributed.worker.profile.enabled": False,
}


def _env_name(key):
    return "DASK_" + key.upper().replace(".", "__").replace("-", "_")


def start(n, housekeeping="light"):
    import dask
    import distributed

    env = {"POCL_MAX_PTHREAD_COUNT": "1"}
    if housekeeping == "light":
        dask.config.set(LIGHT_HOUSEKEEPING)  # the scheduler, in this process
        env.update({_env_name(k): str(v) for k, v in LIGHT_HOUSEKEEPING.items()})  # the workers
    lc = distributed.LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        env=env,
    )
    client = distributed.Client(lc, set_as_default=False)
    client.wait_for_workers(n, timeout=120)
    cores = client.run(_pin)
    return lc, client, cores


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", default="scenes/office/scene.xml")
    p.add_argument("--size", type=int, default=512)
    p.add_argument("--spp", type=int, default=4)
    p.add_argument("--elements", type=int, default=2000)
    p.add_argument("--method", default="two-pass")
    p.add_argument("--repeat", type=int, default=2)
    p.add_argument(
        "--housekeeping",
        choices=("light", "default"),
        default="light",
        help="Dask's periodic housekeeping: light (LIGHT_HOUSEKEEPING) or Dask's defaults",
    )
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)

    from radiosity_cl import Context
    from radiosity_cl.cluster import ClusterPool
    from radiosity_cl.render import api as render_api
    from radiosity_cl.render import tiles
    from radiosity_cl.scene import loader

    load0 = os.getloadavg()
    print(f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; load average {load0}", flush=True)
    ctx = Context(None)
    scene = loader.load_file(args.scene)
    t0 = time.perf_counter()
    sol = ctx.solve(scene, elements=args.elements, seed=1) if args.method == "two-pass" else None
    print(f"radiosity pass on the client: {time.perf_counter() - t0:.1f} s", flush=True)
    kw = dict(method=args.method, spp=args.spp, width=args.size, height=args.size, solution=sol, seed=3)
    clusters = {n: start(n, args.housekeeping) for n in (1, 2)}
    for n, (_, _, cores) in clusters.items():
        print(f"{n} worker(s), pinned to cores {cores}", flush=True)
    times = {1: [], 2: []}
    cold = {1: [], 2: []}  # renders that send the scene data first (a new ClusterPool)
    cpu = {1: [], 2: []}  # (client CPU s, [each worker's CPU s]) per timed render
    images = {}
    try:
        pools = {n: ClusterPool(c, fault_hook=None) for n, (_, c, _) in clusters.items()}
        tiles.MIN_ITEMS, min_items = 1, tiles.MIN_ITEMS  # small chunks: every worker takes some
        for n, pool in pools.items():  # program builds and first uploads on every worker
            for _ in range(5):
                _, lay = render_api.render(
                    ctx, scene, pool=pool, info=True, **dict(kw, width=64, height=64, spp=1)
                )
                if len([f for f in lay["_info"].devices if f["chunks"]]) == n:
                    break
        tiles.MIN_ITEMS = min_items
        for r in range(args.repeat):
            for n, pool in pools.items():
                client = clusters[n][1]
                w0, c0 = client.run(_cpu), time.process_time()
                t = time.perf_counter()
                images[n], _ = render_api.render(ctx, scene, pool=pool, **kw)
                times[n].append(time.perf_counter() - t)
                w1 = client.run(_cpu)
                cpu[n].append((time.process_time() - c0, [w1[w] - w0[w] for w in sorted(w0)]))
                # a new pool sends the scene data again (a first render of this scene)
                t = time.perf_counter()
                with ClusterPool(client) as fresh:
                    render_api.render(ctx, scene, pool=fresh, **kw)
                cold[n].append(time.perf_counter() - t)
                ws = ", ".join(f"{x:.2f}" for x in cpu[n][-1][1])
                print(
                    f"  run {r}: {n} worker(s) {times[n][-1]:.2f} s (scene sent first: {cold[n][-1]:.2f} s); "
                    f"CPU s: client {cpu[n][-1][0]:.2f}, workers {ws}",
                    flush=True,
                )
        ceiling = scheduler_ceiling(2, 3.0)
    finally:
        for lc, c, _ in clusters.values():
            c.close()
            lc.close()
    load1 = os.getloadavg()
    med = {n: statistics.median(v) for n, v in times.items()}
    med_cold = {n: statistics.median(v) for n, v in cold.items()}
    cpu_med = {
        n: dict(
            client=statistics.median(c for c, _ in v),
            workers=[statistics.median(w[i] for _, w in v) for i in range(n)],
        )
        for n, v in cpu.items()
    }
    same = images[1].view(np.uint32).tobytes() == images[2].view(np.uint32).tobytes()
    print(
        f"{args.size}x{args.size} {args.method} {args.spp} spp of {args.scene}: 1 worker {med[1]:.2f} s, "
        f"2 workers {med[2]:.2f} s: {med[1] / med[2]:.2f}x (goal 1.6x); scheduler ceiling {ceiling:.2f}x; "
        f"images bit-identical: {same}; load average {load0} -> {load1}"
    )
    print(
        f"with the scene data sent first (a new ClusterPool): 1 worker {med_cold[1]:.2f} s, 2 workers "
        f"{med_cold[2]:.2f} s: {med_cold[1] / med_cold[2]:.2f}x"
    )
    for n in (1, 2):
        print(
            f"CPU seconds per render, {n} worker(s): client {cpu_med[n]['client']:.2f}, workers "
            f"{', '.join(f'{x:.2f}' for x in cpu_med[n]['workers'])}"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                dict(
                    args=vars(args),
                    seconds=times,
                    median=med,
                    speedup=med[1] / med[2],
                    seconds_scene_sent=cold,
                    median_scene_sent=med_cold,
                    speedup_scene_sent=med_cold[1] / med_cold[2],
                    cpu_seconds=cpu,
                    cpu_seconds_median=cpu_med,
                    ceiling=ceiling,
                    identical=same,
                    load=[load0, load1],
                ),
                f,
                indent=2,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
