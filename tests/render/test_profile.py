"""The profile table accounts for every kernel a render launches (issue 6 §4).

Oracle: an independent tally. pyopencl's enqueue function is wrapped for the duration of a render
(both the module attribute the launch wrapper calls and the one ``Kernel.__call__`` uses), so any
launch that bypasses the launch wrapper is seen too. Then (1) the table's kernel launches equal
the tally's, and (2) the table's kernel totals equal the device busy time — the union of the
tallied events' [start, end] intervals on the profiling clock — within 5 %.
"""

import pyopencl as cl
import pyopencl._cl as _cl
import pytest
from conftest import ROOT

import radiosity_cl as rc

SCENE = ROOT / "scenes" / "cornell_box" / "scene.xml"


def _busy_seconds(events):
    spans = sorted((e.profile.start, e.profile.end) for e in events)
    total, cur_s, cur_e = 0, None, None
    for s, e in spans:
        if cur_e is None or s > cur_e:
            if cur_e is not None:
                total += cur_e - cur_s
            cur_s, cur_e = s, e
        else:
            cur_e = max(cur_e, e)
    if cur_e is not None:
        total += cur_e - cur_s
    return total * 1e-9


@pytest.mark.parametrize("method", ["direct", "two-pass", "reichert", "path"])
def test_profile_accounts_for_every_launch(ctx, monkeypatch, method):
    if len(ctx.devices) != 1:
        pytest.skip("device busy time is a single-queue notion")
    scene = rc.load_file(SCENE)
    tally = []
    real = _cl.enqueue_nd_range_kernel

    def counting(queue, kernel, *a, **kw):
        ev = real(queue, kernel, *a, **kw)
        tally.append((kernel.function_name, ev))
        return ev

    monkeypatch.setattr(_cl, "enqueue_nd_range_kernel", counting)
    monkeypatch.setattr(cl, "enqueue_nd_range_kernel", counting)
    ctx.launcher.clear()
    ctx.render(
        scene,
        method=method,
        spp=2,
        width=24,
        height=24,
        seed=1,
        elements=120 if method in ("two-pass", "reichert") else None,
    )
    ctx.finish()
    monkeypatch.undo()
    rows = [r for r in ctx.launcher.table() if r["kind"] == "kernel"]
    assert tally, "the render launched no kernel?"
    assert sum(r["launches"] for r in rows) == len(tally), (
        f"table has {sum(r['launches'] for r in rows)} launches, pyopencl saw {len(tally)}: "
        f"{sorted({n for n, _ in tally})}"
    )
    table_s = sum(r["total_ms"] for r in rows) * 1e-3
    busy_s = _busy_seconds([e for _, e in tally])
    assert table_s == pytest.approx(busy_s, rel=0.05), (table_s, busy_s)


@pytest.mark.parametrize("method", ["two-pass", "reichert"])
def test_reported_rays_are_those_the_render_launches_counted(ctx, method):
    """RenderInfo.rays (what `render` prints as Mrays/s and the bench divides by) is the sum of the rays
    the render's ray-casting launches counted themselves, Reichert's visibility rays
    (gather_visible, or lightcut gather by default) included; the radiosity pass before it is not
    the render's."""
    scene = rc.load_file(SCENE)
    sol = ctx.solve(scene, elements=120, rays_per_element=64, seed=1, solver="jacobi")
    ctx.launcher.clear()
    _, aovs = ctx.render(scene, method=method, spp=2, width=16, height=16, seed=1, solution=sol, info=True)
    recs = ctx.launcher.records
    assert all(r.name != "formfactor_trace" for r in recs)
    counted = sum(int(r.rays) for r in recs)
    assert counted > 0 and aovs["_info"].rays == counted
    if method == "reichert":
        assert any(r.name in ("gather_visible", "lightcut gather") and r.rays > 0 for r in recs)
