"""A render spread over a Dask cluster (radiosity_cl/cluster.py): two worker processes of a
``LocalCluster`` give the image of one process, also when a worker is killed mid-render.

Oracle: the engine in this process on one device (no pool): every sample is keyed by pixel and
sample and every chunk's result is a function of the chunk alone, so the cluster's image must be
the same bit for bit.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

from radiosity_cl import cluster  # noqa: E402 (after the skip)
from radiosity_cl.render import api as render_api  # noqa: E402
from radiosity_cl.render import tiles  # noqa: E402
from tests.render.scenes import cornell as cornell_scene  # noqa: E402


@pytest.fixture(scope="module")
def client():
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        # one PoCL thread per worker: two workers do not fight over the cores of one
        env={"POCL_MAX_PTHREAD_COUNT": "1"},
    ) as lc:
        with distributed.Client(lc, set_as_default=False) as c:
            c.wait_for_workers(2, timeout=60)
            yield c


@pytest.fixture(scope="module")
def cornell():
    return cornell_scene()


def _one_device(ctx):
    if len(ctx.devices) > 1:
        pytest.skip("a multi-device context")
    return ctx


def _small(monkeypatch):
    # several passes (2 + 2 + 1 samples) of many small chunks, so that both workers take some
    monkeypatch.setattr(render_api, "SAMPLES_PER_LAUNCH", 40 * 30 * 2)
    monkeypatch.setattr(tiles, "MIN_ITEMS", 1)


@pytest.mark.parametrize(
    "method, rfilter",
    [
        ("two-pass", None),  # the box filter: samples and film of a band on one worker
        ("path", ("gaussian", 2.0, 0.5)),  # samples, then film bands gathered from them
    ],
)
def test_cluster_image_identical_to_one_process(ctx, client, cornell, monkeypatch, method, rfilter):
    ctx = _one_device(ctx)
    _small(monkeypatch)
    sol = ctx.solve(cornell, elements=200, rays_per_element=64, seed=2) if method == "two-pass" else None
    kw = dict(method=method, spp=5, width=40, height=30, solution=sol, seed=9, rfilter=rfilter, info=True)
    a, la = render_api.render(ctx, cornell, **kw)
    with cluster.ClusterPool(client) as pool:
        b, lb = render_api.render(ctx, cornell, pool=pool, **kw)
    assert a.view(np.uint32).tobytes() == b.view(np.uint32).tobytes()
    ia, ib = la["_info"], lb["_info"]
    assert ia.rays == ib.rays and ib.spp_done == 5
    assert len(ib.devices) == 2 and all(f["chunks"] > 0 for f in ib.devices)  # both workers rendered
    assert abs(sum(f["share"] for f in ib.devices) - 1.0) < 1e-9


def test_scene_data_sent_once_and_passes_overlap(ctx, client, cornell, monkeypatch):
    """Two renders of one scene and solution over a cluster: the scene data (scene, BVH,
    radiosity values) are scattered to the workers once, each render's camera part once per
    render; every pass after the first was submitted before the previous pass was collected;
    the images are one process's, bit for bit."""
    ctx = _one_device(ctx)
    _small(monkeypatch)
    sol = ctx.solve(cornell, elements=200, rays_per_element=64, seed=2)
    kw = dict(method="two-pass", spp=5, width=40, height=30, solution=sol, seed=9)
    a, _ = render_api.render(ctx, cornell, **kw)
    b_kw = dict(kw, seed=10)
    b, _ = render_api.render(ctx, cornell, **b_kw)
    events = []
    with cluster.ClusterPool(client) as pool:
        scatter = pool.client.scatter
        monkeypatch.setattr(
            pool.client, "scatter", lambda data, **k: events.append(type(data).__name__) or scatter(data, **k)
        )
        submit, result = pool.submit, cluster._Batch.result
        monkeypatch.setattr(
            pool, "submit", lambda job, ch: events.append(("submit", ch[0][1])) or submit(job, ch)
        )
        monkeypatch.setattr(
            cluster._Batch,
            "result",
            lambda self, *x: events.append(("collect", self.futures[0].key)) or result(self, *x),
        )
        a2, _ = render_api.render(ctx, cornell, pool=pool, **kw)
        b2, _ = render_api.render(ctx, cornell, pool=pool, **b_kw)
    assert a.view(np.uint32).tobytes() == a2.view(np.uint32).tobytes()
    assert b.view(np.uint32).tobytes() == b2.view(np.uint32).tobytes()
    assert events.count("SceneData") == 1 and events.count("PassJob") == 2  # scene once, camera per render
    subs = [e[1] for e in events if isinstance(e, tuple) and e[0] == "submit"]
    # render_api's passes of 2 + 2 + 1 samples per pixel (_small): s0 = 0, 2, 4, twice
    assert subs == [0, 2, 4, 0, 2, 4]
    order = [e for e in events if isinstance(e, tuple)]
    # each render: submit 0, submit 2, collect, submit 4, collect, collect
    kinds = [e[0] for e in order]
    assert kinds == ["submit", "submit", "collect", "submit", "collect", "collect"] * 2


class KillOnce:
    """On the worker: SIGKILL its own process before chunk *at* of a map, once in all (a marker
    file says it happened)."""

    def __init__(self, marker, at):
        self.marker, self.at = str(marker), int(at)

    def __call__(self, index):
        if index == self.at and not os.path.exists(self.marker):
            with open(self.marker, "w") as f:
                f.write(str(os.getpid()))
            os.kill(os.getpid(), signal.SIGKILL)


def test_a_worker_killed_mid_render_gives_the_same_image(ctx, client, cornell, monkeypatch, tmp_path):
    ctx = _one_device(ctx)
    _small(monkeypatch)
    kw = dict(method="direct", spp=5, width=40, height=30, seed=4, info=True)
    a, la = render_api.render(ctx, cornell, **kw)
    pids = set(client.run(os.getpid).values())
    marker = tmp_path / "killed"
    with cluster.ClusterPool(client, fault_hook=KillOnce(marker, at=3)) as pool:
        b, lb = render_api.render(ctx, cornell, pool=pool, **kw)
    assert marker.exists() and int(marker.read_text()) in pids  # a worker died mid-render
    assert a.tobytes() == b.tobytes()
    assert la["_info"].rays == lb["_info"].rays  # each chunk's result kept once
    client.wait_for_workers(2, timeout=60)  # the nanny restarts it for the next test


def test_cli_unreachable_scheduler_is_one_line_exit_2(tmp_path):
    scene = os.path.join(os.path.dirname(__file__), "..", "..", "scenes", "cornell_box", "scene.xml")
    r = subprocess.run(
        [sys.executable, "-m", "radiosity_cl.cli", "render", scene, "-o", str(tmp_path / "x.exr")]
        + ["--width", "8", "--height", "8", "--spp", "1", "--scheduler", "tcp://127.0.0.1:9"],
        capture_output=True,
        text=True,
        env=dict(os.environ, DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT="2s"),
        timeout=120,
    )
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot reach the Dask scheduler" in lines[0], r.stderr
    assert not (tmp_path / "x.exr").exists()


def test_without_dask_a_one_line_error_exit_2(tmp_path):
    scene = os.path.join(os.path.dirname(__file__), "..", "..", "scenes", "cornell_box", "scene.xml")
    code = (
        "import sys; sys.modules['distributed'] = None; from radiosity_cl.cli import main; "
        f"sys.argv = ['radiosity-cl', 'render', {scene!r}, '-o', {str(tmp_path / 'x.exr')!r}, "
        "'--scheduler', 'tcp://127.0.0.1:9']; sys.exit(main())"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "needs dask.distributed" in lines[0], r.stderr
