"""The device pool (radiosity_cl/device/pool.py): chunks handed out to every device, results in
chunk order, the same image and form factors as one device, faults re-run elsewhere.

Oracles: the chunks themselves (a job whose result is a function of its chunk), and the engine
on one device (the pool must give its image and F bit for bit: the same kernels on the same CPU,
every sample keyed by pixel and sample, every ray by element and ray).
"""

from __future__ import annotations

import collections
import threading
import time
import warnings

import numpy as np
import pytest

from radiosity_cl.device import pool as P
from radiosity_cl.errors import DeviceError
from radiosity_cl.geometry.elements import build_elements
from radiosity_cl.radiosity import api, pooled, testscenes
from radiosity_cl.radiosity.formfactors import compute_form_factors
from radiosity_cl.render import api as render_api
from radiosity_cl.render import tiles
from tests.render.scenes import cornell as cornell_scene


@pytest.fixture
def tpool(split_ctx):
    """A thread pool over the two sub-devices, attached to the split context for the test."""
    pool = P.DevicePool(split_ctx, mode="threads")
    old = P.attach(split_ctx, pool, close_old=False)
    yield pool
    P.attach(split_ctx, old)


class Squares(P.Job):
    """Host arithmetic: the result of chunk c is c * c; counts the runs of every chunk."""

    name = "squares"

    def __init__(self, fail_on=None):
        super().__init__()
        self.runs = collections.Counter()
        self.per_device = collections.Counter()
        self.lock = threading.Lock()
        self.fail_on = fail_on  # (device, n): raise once on that device's n-th chunk (from 0)

    def run(self, ctx, state, chunk):
        dev = ctx.devices[0].int_ptr
        with self.lock:
            n = self.per_device[dev]
            self.per_device[dev] += 1
            if self.fail_on is not None and self.fail_on == (dev, n):
                self.fail_on = None
                raise RuntimeError("injected fault")
            self.runs[chunk] += 1
        return chunk * chunk


def test_results_in_chunk_order(tpool):
    chunks = list(np.random.default_rng(3).permutation(60))
    seen = []
    out = tpool.map(Squares(), chunks, on_result=lambda i, r: seen.append(i))
    assert out == [c * c for c in chunks]
    assert seen == list(range(60))  # delivered in order, each once
    figs = tpool.figures()
    assert sum(f["chunks"] for f in figs) == 60 and abs(sum(f["share"] for f in figs) - 1) < 1e-12


def test_a_faster_device_takes_more_chunks(tpool):
    def slow_first(device, k):
        if device == 0:
            time.sleep(0.03)

    tpool.fault_hook = slow_first
    job = Squares()
    t0 = time.perf_counter()
    tpool.map(job, range(40))
    wall = time.perf_counter() - t0
    f0, f1 = tpool.figures()
    assert f0["chunks"] + f1["chunks"] == 40
    assert f1["chunks"] > 2 * f0["chunks"], (f0, f1)
    assert f0["busy_s"] >= 0.03 * f0["chunks"]
    # the hook's sleep is handing out, not the chunk's own work; busy + idle is the map's time
    assert f0["busy_s"] - f0["compute_s"] >= 0.03 * f0["chunks"] > 0
    for f in (f0, f1):
        assert 0 <= f["compute_s"] <= f["busy_s"] and f["idle_s"] >= 0
        assert 0.8 * wall - 0.01 <= f["busy_s"] + f["idle_s"] <= wall


def test_a_failed_chunk_runs_again_elsewhere_once(tpool):
    job = Squares(fail_on=(tpool.members[0].ctx.devices[0].int_ptr, 2))
    tpool.fault_hook = lambda d, k: time.sleep(0.02) if d == 1 else None  # device 0 surely takes 3
    with pytest.warns(P.DeviceFaultWarning, match=r"device '0: .*' failed on chunk \d+ of squares"):
        out = tpool.map(job, list(range(30)))
    assert out == [c * c for c in range(30)]
    assert job.runs == collections.Counter(range(30))  # every chunk ran to the end exactly once
    f0, f1 = tpool.figures()
    assert f0["failures"] == 1 and f1["failures"] == 0
    assert f0["chunks"] + f1["chunks"] == 30
    assert tpool.failed == [tpool.members[0].name]
    # the failed device takes no more chunks until it is readmitted
    tpool.reset_figures()
    tpool.map(Squares(), range(8))
    assert tpool.figures()[0]["chunks"] == 0
    tpool.readmit()
    assert tpool.failed == []


def test_every_device_failing_is_an_error(tpool):
    def boom(device, k):
        raise RuntimeError(f"device {device} is gone")

    tpool.fault_hook = boom
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", P.DeviceFaultWarning)
        with pytest.raises(DeviceError, match="every device of the pool failed.*is gone"):
            tpool.map(Squares(), range(5))


def test_select_all_and_lists():
    from radiosity_cl.device import devices

    everything = devices.discover()
    assert [d.int_ptr for d in devices.select("all")] == [d.int_ptr for d in everything]
    with pytest.raises(DeviceError, match="twice"):
        devices.select("0,0")
    with pytest.raises(DeviceError, match="empty item"):
        devices.select("0,")
    try:
        subs = devices.select("cpu:split=2")
    except DeviceError as exc:
        pytest.skip(str(exc))
    assert len(subs) == 2 and all(d.parent_device is not None for d in subs)
    assert P.default_mode(subs) in P.MODES


def test_chunk_ranges_cover_once():
    for n, parts, minimum in ((0, 4, 1), (1, 4, 1), (10, 3, 1), (100, 12, 30), (7, 100, 1)):
        r = P.chunk_ranges(n, parts, minimum)
        cover = [i for a, b in r for i in range(a, b)]
        assert cover == list(range(n))
        if n:
            assert all(b - a >= min(minimum, n) for a, b in r[:-1])


def test_round_pieces_cover_every_shot_once(monkeypatch):
    """A round's shots laid end to end and cut: every ray of every shot in exactly one piece, in
    order; one piece per device for a small round, more only where each keeps SHOT_PIECE_RAYS,
    none below SHOT_MIN_RAYS (a tiny round goes to one device)."""
    monkeypatch.setattr(pooled, "SHOT_MIN_RAYS", 100)
    monkeypatch.setattr(pooled, "SHOT_PIECE_RAYS", 1000)
    cases = [
        ([3300, 63000], 2, 4),
        ([63000], 1, 2),
        ([4100], 2, 4),
        ([1900], 2, 2),
        ([150], 2, 1),
        ([50, 0, 40], 3, 1),
    ]
    cases += [([10, 20, 30, 40], 4, 1), ([500, 1500], 2, 2), ([5000, 5000], 2, 4), ([0], 2, 0)]
    for sizes, devices, want in cases:
        pieces = pooled.round_pieces(sizes, devices)
        assert len(pieces) == want, (sizes, devices, pieces)
        seen = [(k, a + i) for segs in pieces for k, a, nb in segs for i in range(nb)]
        assert seen == [(k, i) for k, n in enumerate(sizes) for i in range(n)], (sizes, devices)
        assert all(nb > 0 for segs in pieces for _, _, nb in segs)
        if len(pieces) > 1:
            assert all(sum(nb for _, _, nb in segs) >= 100 for segs in pieces[:-1])


def test_stochastic_shots_survive_a_device_failure(ctx, split_ctx, tpool, monkeypatch):
    """A device that fails a piece of a round: the piece re-runs on the other, the solution is one
    device's bit for bit and every ray is counted once."""
    from radiosity_cl.radiosity import stochastic
    from radiosity_cl.radiosity.formfactors import DeviceMesh

    ctx = _one_device(ctx)
    mesh = build_elements(testscenes.cornell_like(), elements=200)
    kw = {"rays_per_iteration": 30000, "seed": 5, "target_error": None, "max_iterations": 4}
    a = stochastic.solve(ctx, mesh, DeviceMesh(ctx, mesh), **kw)

    taken = collections.Counter()

    def fail_device_1(device, k):  # k counts a device's chunks of one map (one round)
        taken[device] += 1
        if device == 0:
            time.sleep(0.01)  # device 1 surely takes a piece of most rounds
        elif taken[1] == 3:
            raise RuntimeError("injected fault")

    tpool.fault_hook = fail_device_1
    monkeypatch.setattr(pooled, "SHOT_MIN_RAYS", 512)
    with pytest.warns(P.DeviceFaultWarning, match="device '1: .*stochastic shots"):
        b = stochastic.solve(split_ctx, mesh, DeviceMesh(split_ctx, mesh), **kw)
    tpool.readmit()
    for x, y in zip(a[:3], b[:3]):
        np.testing.assert_array_equal(x, y)
    figs = tpool.figures()
    assert figs[1]["failures"] == 1 and figs[1]["chunks"] == 2  # 2 done, then no more
    assert sum(f["rays"] for f in figs) == b[3]["rays"] == a[3]["rays"]


# {{{ the engine on the pool against one device


def _one_device(ctx):
    if len(ctx.devices) > 1:
        pytest.skip("a multi-device context")
    return ctx


def test_form_factors_identical_and_counted_once(ctx, split_ctx, tpool, monkeypatch):
    ctx = _one_device(ctx)
    mesh = build_elements(testscenes.cornell_like(), elements=200)
    K = 128
    a = compute_form_factors(ctx, mesh, K, seed=11)

    class Flaky(pooled.FormFactorJob):
        """Fails once on device 1 after its launch: the launch's rays must not be counted."""

        failed = False

        def run(self, c, st, chunk):
            r = super().run(c, st, chunk)
            if c is tpool.members[1].ctx and not Flaky.failed:
                Flaky.failed = True
                raise RuntimeError("injected after the trace")
            return r

    monkeypatch.setattr(pooled, "MIN_RAYS", 1)  # many small chunks
    monkeypatch.setattr(pooled, "FormFactorJob", Flaky)
    tpool.fault_hook = lambda device, k: time.sleep(0.05) if device == 0 else None  # device 1 takes some
    split_ctx.launcher.clear()
    with pytest.warns(P.DeviceFaultWarning, match="device '1: "):
        b = compute_form_factors(split_ctx, mesh, K, seed=11)
    assert Flaky.failed
    for name in ("row_ptr", "cols", "vals"):
        np.testing.assert_array_equal(getattr(a.F, name), getattr(b.F, name))
    np.testing.assert_array_equal(a.counts, b.counts)
    np.testing.assert_array_equal(a.escaped, b.escaped)
    rows = {r["name"]: r for r in split_ctx.launcher.table()}
    assert rows["formfactor_trace"]["rays"] == mesh.n_elements * K  # the failed launch is dropped
    figs = tpool.figures()
    assert sum(f["rays"] for f in figs) == mesh.n_elements * K
    assert figs[1]["failures"] == 1


def test_stochastic_shots_identical(ctx, split_ctx, tpool, monkeypatch):
    from radiosity_cl.radiosity import stochastic
    from radiosity_cl.radiosity.formfactors import DeviceMesh

    ctx = _one_device(ctx)
    mesh = build_elements(testscenes.cornell_like(), elements=200)
    kw = {"rays_per_iteration": 30000, "seed": 5, "target_error": None, "max_iterations": 3}
    a = stochastic.solve(ctx, mesh, DeviceMesh(ctx, mesh), **kw)
    monkeypatch.setattr(pooled, "SHOT_MIN_RAYS", 512)
    b = stochastic.solve(split_ctx, mesh, DeviceMesh(split_ctx, mesh), **kw)
    for x, y in zip(a[:3], b[:3]):
        np.testing.assert_array_equal(x, y)
    figs = tpool.figures()
    assert all(f["chunks"] > 0 for f in figs)
    rays = sum(f["rays"] for f in figs)
    assert rays == b[3]["rays"]  # each ray counted once


@pytest.mark.parametrize("solver", ["jacobi", "stochastic"])
def test_radiosity_pass_identical_on_the_pool(ctx, split_ctx, tpool, monkeypatch, solver):
    """The whole pass (pilot, form factors, reciprocity, Jacobi, error estimates; or every shot of
    stochastic Jacobi, a regular iteration's two shots in one round of chunks) on the pool gives
    one device's solution and estimates bit for bit, with every device taking chunks and no
    element mesh built in the client (its members trace, each with its own)."""
    from radiosity_cl.radiosity import formfactors

    ctx = _one_device(ctx)
    scene = testscenes.cornell_like()
    mesh = build_elements(scene, elements=200)
    kw = dict(mesh=mesh, seed=7, solver=solver, target_error=0.08)
    a = ctx.solve(scene, **kw)
    monkeypatch.setattr(pooled, "SHOT_MIN_RAYS", 512)
    built = []
    init = formfactors.DeviceMesh.__init__
    monkeypatch.setattr(
        formfactors.DeviceMesh, "__init__", lambda self, c, m: built.append(c) or init(self, c, m)
    )
    tpool.reset_figures()
    b = split_ctx.solve(scene, **kw)
    assert split_ctx not in built and len(built) == len(tpool)  # one per member, none in the client
    for name in ("B", "H_direct", "H_indirect"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    for key in ("rays_per_element", "rays", "rel_error_indirect", "rel_error_total", "iterations"):
        assert a.stats[key] == b.stats[key], key
    assert all(f["chunks"] > 0 for f in tpool.figures())
    assert sum(f["rays"] for f in tpool.figures()) == b.stats["rays"] + (
        mesh.n_elements * api.PILOT_RAYS if solver == "jacobi" else 0
    )


def test_run_chunks_of_a_pickled_job(split_ctx):
    """A cluster worker's entry point: the job crosses a pickle, any cut of it gives the same rows."""
    import pickle

    mesh = build_elements(testscenes.cornell_like(), elements=200)
    job = pickle.loads(pickle.dumps(pooled.FormFactorJob(mesh, 64, 8, 3)))
    n = mesh.n_elements
    a = P.run_chunks(job, [(0, n)], device="cpu")
    b = P.run_chunks(job, [(0, 37), (37, 63), (100, n - 100)], device="cpu:split=2")  # (first, count)
    for k in range(5):
        np.testing.assert_array_equal(a[0][k], np.concatenate([r[k] for r in b]))


@pytest.fixture(scope="module")
def cornell():
    return cornell_scene()


@pytest.mark.parametrize(
    "method, rfilter, aovs",
    [
        ("two-pass", None, ("albedo",)),  # the box filter: samples and film on one device per band
        ("two-pass", None, ("element", "albedo", "depth")),  # the element ids need the samples
        ("two-pass", ("gaussian", 2.0, 0.5), ("element", "albedo", "depth")),
        ("path", ("tent", 1.5, 0.5), ("element", "albedo", "depth")),
    ],
)
def test_render_identical_to_one_device(ctx, split_ctx, tpool, cornell, monkeypatch, method, rfilter, aovs):
    ctx = _one_device(ctx)
    scene = cornell
    sol = ctx.solve(scene, elements=200, rays_per_element=64, seed=2) if method == "two-pass" else None
    # several passes of 2 + 2 + 1 samples, and many small chunks
    monkeypatch.setattr(render_api, "SAMPLES_PER_LAUNCH", 40 * 30 * 2)
    monkeypatch.setattr(tiles, "MIN_ITEMS", 1)
    kw = dict(method=method, spp=5, width=40, height=30, solution=sol, seed=9, rfilter=rfilter, info=True)
    a, la = ctx.render(scene, aovs=aovs, **kw)
    b, lb = split_ctx.render(scene, aovs=aovs, **kw)
    assert a.view(np.uint32).tobytes() == b.view(np.uint32).tobytes()
    for name in aovs:
        np.testing.assert_array_equal(la[name], lb[name])
    ia, ib = la["_info"], lb["_info"]
    assert ia.rays == ib.rays and ib.spp_done == 5
    assert ia.devices is None and len(ib.devices) == 2
    assert sum(f["rays"] for f in ib.devices) == ib.rays  # each sample's rays counted once
    assert all(f["chunks"] > 0 for f in ib.devices)


def test_render_survives_a_device_failure(ctx, split_ctx, tpool, cornell, monkeypatch):
    ctx = _one_device(ctx)
    monkeypatch.setattr(tiles, "MIN_ITEMS", 1)
    kw = dict(method="direct", spp=3, width=32, height=24, seed=4, info=True)
    a, _ = ctx.render(cornell, **kw)

    def second_chunk_of_device_1(device, k):
        if device == 0:
            time.sleep(0.05)  # device 1 surely takes more than one chunk
        if device == 1 and k == 1:
            raise RuntimeError("injected device fault")

    tpool.fault_hook = second_chunk_of_device_1
    with pytest.warns(P.DeviceFaultWarning, match="device '1: .*injected device fault"):
        b, lb = split_ctx.render(cornell, **kw)
    np.testing.assert_array_equal(a, b)
    figs = lb["_info"].devices
    assert figs[1]["failures"] == 1 and sum(f["rays"] for f in figs) == lb["_info"].rays


def test_consistency_report(split_ctx, cornell):
    rows = tiles.consistency_report(
        split_ctx, cornell, mode="threads", method="direct", spp=2, width=24, height=16, seed=1
    )
    assert len(rows) == 2
    assert all(r["bit_identical"] and r["max_abs_diff"] == 0.0 for r in rows)
    assert "identical" in tiles.format_consistency(rows)


# }}}


def test_process_members_identical_and_a_killed_worker(ctx, split_ctx, cornell, monkeypatch):
    """Worker processes (one pinned core each): the same image; a worker killed mid-render has
    its chunk re-run by the other."""
    import os
    import signal

    ctx = _one_device(ctx)
    monkeypatch.setattr(tiles, "MIN_ITEMS", 1)
    kw = dict(method="direct", spp=2, width=32, height=24, seed=6)
    a, _ = ctx.render(cornell, **kw)
    pool = P.DevicePool(split_ctx, mode="processes")
    old = P.attach(split_ctx, pool, close_old=False)
    try:
        assert all(m.kind == "process" for m in pool.members)
        pids = [f.result() for f in pool.start()]
        assert all(n == 1 for _, n in pids)  # each pinned to one core
        b, _ = split_ctx.render(cornell, **kw)
        assert a.tobytes() == b.tobytes()
        # stochastic Jacobi's rounds (pieces of several shots, their tables pickled to the workers)
        scene = testscenes.cornell_like()
        mesh = build_elements(scene, elements=200)
        skw = dict(mesh=mesh, seed=3, solver="stochastic", target_error=None, max_iterations=3)
        sa, sb = ctx.solve(scene, **skw), split_ctx.solve(scene, **skw)
        for name in ("B", "H_direct", "H_indirect"):
            np.testing.assert_array_equal(getattr(sa, name), getattr(sb, name))
        assert all(f["chunks"] > 0 for f in sb.stats["devices"])

        killed = threading.Event()

        def kill_worker_0(device, k):
            if device == 0 and k == 1:
                os.kill(pids[0][0], signal.SIGKILL)
                time.sleep(0.2)
                killed.set()
            elif device == 1 and k >= 2:
                # on a loaded machine device 1 could take every chunk before device 0 took its
                # second: it waits for the kill (the render has a dozen chunks a pass)
                killed.wait(60)

        pool.fault_hook = kill_worker_0
        with pytest.warns(P.DeviceFaultWarning, match="device '0: "):
            c, _ = split_ctx.render(cornell, **kw)
        assert a.tobytes() == c.tobytes()
    finally:
        P.attach(split_ctx, old)
