"""``radiosity-cl bench``: rows match the schema, a plot and a summary are written, and
``--compare`` flags a slowed or perturbed configuration but not an identical one.

Most tests drive the runner with a stand-in engine (so they do not depend on the solver and
renderer, and take well under a second of work); one test runs the real engine on the Cornell
box at a tiny size when it is importable, and one runs the Mitsuba 3 peer.
"""

from __future__ import annotations

import argparse
import copy
import json
import time
import types
from pathlib import Path

import numpy as np
import pytest

from radiosity_cl.bench import cli as bench_cli
from radiosity_cl.bench import compare as cmp
from radiosity_cl.bench import schema
from radiosity_cl.bench.references import Reference
from radiosity_cl.bench.runner import BenchConfig, engine_available, phase_of, run_bench
from radiosity_cl.device.launch import Launcher, LaunchRecord
from radiosity_cl.device.programs import BuildRecord

ROOT = Path(__file__).resolve().parents[2]

CORNELL = str(ROOT / "scenes" / "cornell_box" / "scene.xml")
W, H = 8, 6


def _reference_image(w=W, h=H):
    yy, xx = np.mgrid[0:h, 0:w]
    base = 0.2 + 0.5 * (xx / w)[..., None] * np.array([1.0, 0.8, 0.6]) + 0.1 * (yy / h)[..., None]
    return base.astype(np.float32)


REF = Reference(_reference_image(), np.full((H, W, 3), 1e-6, np.float32), "given", None, 4096)


class StandInContext:
    def __init__(self):
        self.launcher = Launcher()
        self.programs = types.SimpleNamespace(records=[])
        self.devices = []

    def finish(self):
        pass


class StandInEngine:
    """Images = reference + N(0, (0.2/sqrt(spp))^2) + a bias 0.5/sqrt(elements); each phase sleeps."""

    def __init__(
        self, slow: float = 1.0, sleep: float = 0.002, bias: float = 0.5, broken=(), broken_solve=()
    ):
        self.slow, self.sleep, self.bias = slow, sleep, bias
        self.broken, self.broken_solve = set(broken), set(broken_solve)
        self.built = set()
        self.calls = []

    def context(self, spec):
        return StandInContext()

    def describe(self, ctx, spec):
        return dict(
            spec=str(spec),
            name=f"stand-in {spec}",
            platform="test",
            driver="0",
            compute_units=1,
            sub_devices=2 if "split" in str(spec) else 1,
        )

    def load(self, path, width, height, spp, defines):
        return types.SimpleNamespace(triangles=np.zeros((36, 3), np.int32))

    def _work(self, ctx, name, units=1.0, rays=0):
        t0 = time.perf_counter()
        time.sleep(self.sleep * self.slow * units)
        ctx.launcher.records.append(LaunchRecord(name, None, (), rays, time.perf_counter() - t0))

    def solve(self, ctx, scene, elements, rays_per_element, solver, seed, iterations=None):
        self.calls.append(("solve", elements, seed))
        if elements in self.broken_solve:
            raise RuntimeError(f"solver exploded at {elements} elements")
        self._work(ctx, "[host] meshing")
        self._work(ctx, "formfactor_rays", elements / 256, rays=elements * 100)
        self._work(ctx, "jacobi_step")
        return types.SimpleNamespace(
            n_elements=elements, stats={"iterations": 12, "device_bytes": elements * 1000}
        )

    def render(
        self, ctx, scene, method, spp, shadow_rays, width, height, solution, elements, seed, denoise=False
    ):
        self.calls.append(("render", method + ("+denoise" if denoise else ""), spp, elements, seed))
        if method in self.broken and spp > 1:
            raise AttributeError(f"kernel for {method} not found")
        if method not in self.built:
            self.built.add(method)
            ctx.programs.records.append(BuildRecord(f"render_{method}.cl", "", "", 0.25, False))
        self._work(ctx, f"render_{method}", spp / 4, rays=width * height * spp)
        rng = np.random.default_rng([seed, spp, elements or 0, len(method)])
        mean = _reference_image(width, height)
        img = mean + rng.normal(0, 0.2 / np.sqrt(spp) / (4 if denoise else 1), mean.shape)
        if denoise:
            self._work(ctx, "denoise", 0.5)
        if elements:
            img = img + self.bias / np.sqrt(elements)
        return img.astype(np.float32), dict(device_bytes=4096)


def _config(**kw):
    base = dict(
        scenes=[CORNELL],
        methods=["direct", "two-pass", "path"],
        spp=[1, 4],
        elements=[16, 64],
        devices=["0", "cpu:split=2"],
        width=W,
        height=H,
        repeat=2,
        mitsuba_spp=[],
        flip=False,
    )
    base.update(kw)
    return BenchConfig(**base)


def _args(*argv):
    p = argparse.ArgumentParser()
    bench_cli.add_arguments(p)
    return p.parse_args(list(argv))


@pytest.fixture(scope="module")
def standin_doc():
    return run_bench(_config(), engine=StandInEngine(), reference_fn=lambda cfg, path: REF, peer=False)


# {{{ the runner's rows


def test_rows_cover_the_grid_and_match_the_schema(standin_doc):
    schema.validate_document(standin_doc)
    rows = standin_doc["rows"]
    # per device config x repeat: direct 2 spp + path 2 spp + two-pass 2 spp x 2 element counts = 8
    assert len(rows) == 2 * 2 * 8
    assert {r["device"]["spec"] for r in rows} == {"0", "cpu:split=2"}
    assert {r["params"]["seed"] for r in rows} == {0, 1}
    tp = [r for r in rows if r["method"] == "two-pass"]
    assert {r["params"]["elements"] for r in tp} == {16, 64}
    assert all(r["params"]["elements"] is None for r in rows if r["method"] != "two-pass")
    src = standin_doc["source"]  # None outside a git checkout
    assert src is None or (len(src["commit"]) == 40 and isinstance(src["dirty"], bool))
    for r in rows:
        assert r["format_version"] == schema.FORMAT_VERSION and r["project_version"]
        assert r["scene"]["name"] == "cornell_box" and r["scene"]["triangles"] == 36


def test_phases_and_rays_are_attributed(standin_doc):
    tp = [r for r in standin_doc["rows"] if r["method"] == "two-pass"][0]
    s = tp["seconds"]
    for phase in ("meshing", "form_factors", "solve", "render"):
        assert s[phase] > 0, phase
    assert s["build"] == pytest.approx(0.25)  # the warm-up's cold build, not part of total
    assert s["total"] >= s["meshing"] + s["form_factors"] + s["solve"] + s["render"] - 1e-9
    assert tp["rays"] == tp["params"]["elements"] * 100 + W * H * tp["params"]["spp"]
    assert tp["rays_per_s"] > 0
    assert tp["elements_actual"] == tp["params"]["elements"]
    # the engine reported its memory: that figure wins over the buffer accounting
    assert tp["memory"]["device_bytes_peak"] == tp["params"]["elements"] * 1000
    assert tp["memory"]["source"] == "engine (solution.stats)"
    direct = [r for r in standin_doc["rows"] if r["method"] == "direct"][0]
    assert direct["seconds"]["solve"] == 0 and direct["seconds"]["render"] > 0
    assert direct["memory"]["source"].startswith("pyopencl.Buffer accounting")
    assert direct["memory"]["render_reported_bytes"] == 4096


def test_errors_follow_the_stand_in_noise(standin_doc):
    # relMSE of reference + N(0, s^2) is s^2 * mean(1/(r^2+0.01)) (within ~25% at 144 values)
    r = REF.mean.astype(np.float64)
    for row in standin_doc["rows"]:
        if row["method"] == "direct":
            s = 0.2 / np.sqrt(row["params"]["spp"])
            assert row["error"]["relmse"] == pytest.approx(s * s * np.mean(1 / (r * r + 0.01)), rel=0.4)
            assert row["error"]["reference_floor"] == pytest.approx(np.mean(1e-6 / (r * r + 0.01)), rel=1e-4)
            assert row["reference"] == dict(source="given", path=None, spp=4096)


def test_denoised_rows_have_their_own_render_and_label():
    eng = StandInEngine()
    doc = run_bench(
        _config(methods=["path", "two-pass"], denoise=["path"]),
        engine=eng,
        reference_fn=lambda cfg, path: REF,
        peer=False,
    )
    rows = {(r["method"], r["params"]["spp"], r["params"]["elements"]): r for r in doc["rows"]}
    assert {m for m, _, _ in rows} == {"path", "path+denoise", "two-pass"}
    for (m, spp, _), r in rows.items():
        if m == "path+denoise":
            schema.validate_row(r)
            assert r["params"]["shadow_rays"] is None  # a path row, whatever its label
            assert ("render", "path+denoise", spp, None, 0) in eng.calls
            assert r["error"]["relmse"] < rows[("path", spp, None)]["error"]["relmse"]


def test_solution_is_shared_across_methods_and_spp():
    eng = StandInEngine()
    run_bench(
        _config(methods=["two-pass", "direct"], devices=["0"], repeat=1),
        engine=eng,
        reference_fn=lambda c, p: REF,
        peer=False,
    )
    solves = [c for c in eng.calls if c[0] == "solve"]
    assert solves == [("solve", 16, 0), ("solve", 16, 0), ("solve", 64, 0)]  # warm-up, then one per count
    # per-method element counts: solves cover the union, each method renders only its own counts
    eng = StandInEngine()
    doc = run_bench(
        _config(
            methods=["two-pass", "rushmeier"],
            devices=["0"],
            repeat=1,
            spp=[1],
            method_elements={"rushmeier": [16]},
            elements=[16, 64],
        ),
        engine=eng,
        reference_fn=lambda c, p: REF,
        peer=False,
    )
    assert [c[1] for c in eng.calls if c[0] == "solve"] == [16, 16, 64]
    assert sorted((r["method"], r["params"]["elements"]) for r in doc["rows"]) == [
        ("rushmeier", 16),
        ("two-pass", 16),
        ("two-pass", 64),
    ]


def test_solve_timings_map_to_phases():
    from radiosity_cl.bench.runner import stats_phases

    timings = dict(
        meshing=0.1,
        bvh_upload=0.2,
        pilot=0.3,
        form_factor_trace=0.4,
        form_factor_assembly=0.5,
        solve=0.6,
        gather=0.7,
        total=9.0,
    )
    got = stats_phases({"timings": timings, "n_elements": 5})
    assert got == pytest.approx(dict(meshing=0.1, bvh=0.2, form_factors=1.2, solve=1.3))


def test_buffer_accounting_counts_live_and_peak_bytes():
    cl = pytest.importorskip("pyopencl")
    from radiosity_cl.bench.runner import BufferTracker
    from radiosity_cl.device.devices import discover

    if not discover():
        pytest.skip("no OpenCL device")
    ctx = cl.Context([discover()[0]])
    with BufferTracker() as t:
        a = cl.Buffer(ctx, cl.mem_flags.READ_WRITE, 1000)
        b = cl.Buffer(ctx, cl.mem_flags.READ_WRITE, 3000)
        assert (t.live, t.peak) == (4000, 4000) and isinstance(a, cl.Buffer)
        del b
        import gc

        gc.collect()
        assert (t.live, t.peak) == (1000, 4000)
        t.reset_peak()
        assert t.peak == 1000
        del a
    assert (
        cl.Buffer is not type(None)
        and cl.Buffer.__name__ == "Buffer"
        and not hasattr(t, "_orig")
        or t._orig is None
    )


def test_device_lists():
    from radiosity_cl.bench.runner import parse_devices
    from radiosity_cl.device.devices import discover

    assert parse_devices("0, cpu:split=2") == ["0", "cpu:split=2"]
    assert parse_devices(None) == ["cpu"]
    n = len(discover())
    if n:
        assert parse_devices("all") == [str(i) for i in range(n)]
        assert parse_devices("all,cpu:split=2,0") == [str(i) for i in range(n)] + ["cpu:split=2"]


def test_a_failing_method_or_solve_is_recorded_and_the_rest_runs(tmp_path):
    eng = StandInEngine(broken={"path"}, broken_solve={64})
    doc = run_bench(
        _config(devices=["0"], repeat=1, elements=[16, 64]),
        engine=eng,
        reference_fn=lambda c, p: REF,
        peer=False,
    )
    schema.validate_document(doc)
    got = {(f["what"], f["method"], f["elements"]) for f in doc["failures"]}
    assert got == {("warm-up render", "path", None), ("solve", None, 64)}
    assert "kernel for path not found" in [f for f in doc["failures"] if f["method"] == "path"][0]["error"]
    methods = {(r["method"], r["params"]["elements"]) for r in doc["rows"]}
    assert methods == {("direct", None), ("two-pass", 16)}
    path = tmp_path / "bench.json"
    path.write_text(json.dumps(doc))
    from radiosity_cl.bench.report import summary_markdown

    assert "## Failures" in summary_markdown(doc) and "solver exploded" in summary_markdown(doc)
    # the command still writes its files, and says so with exit code 2
    args = _args(
        CORNELL,
        "--methods",
        "direct,path",
        "--spp",
        "1,4",
        "--width",
        str(W),
        "--height",
        str(H),
        "--no-mitsuba",
        "-o",
        str(tmp_path / "res"),
        "--quiet",
    )
    assert bench_cli.run(args, engine=StandInEngine(broken={"path"}), reference_fn=lambda c, p: REF) == 2
    assert (tmp_path / "res" / "bench.json").is_file() and (tmp_path / "res" / "summary.md").is_file()


def test_the_renderers_own_report_wins():
    from radiosity_cl.bench.runner import Span, _apply_render_report

    ctx = StandInContext()
    with Span(ctx, "render") as s:
        ctx.launcher.records.append(LaunchRecord("render path", None, (), 10, 0.5))
        ctx.launcher.records.append(LaunchRecord("render path", None, (), 10, 0.5))  # overlapping launches
    assert s.phases["render"] == pytest.approx(1.0) and s.rays == 20
    _apply_render_report(s, dict(rays=1000, phases=dict(render=0.6, bvh_upload=0.1, build=0.01)))
    assert (s.phases["render"], s.phases["bvh"], s.rays, s.ray_seconds) == (0.6, 0.1, 1000, 0.6)


def test_row_memory_is_the_rows_own_allocation():
    cl = pytest.importorskip("pyopencl")
    from radiosity_cl.device.devices import discover

    if not discover():
        pytest.skip("no OpenCL device")
    clctx = cl.Context([discover()[0]])
    mf = cl.mem_flags.READ_WRITE

    class Allocating(StandInEngine):
        def solve(self, ctx, scene, elements, *a, **k):
            scratch = cl.Buffer(clctx, mf, 10_000)  # freed when the solve returns
            kept = cl.Buffer(clctx, mf, elements * 100)  # kept alive by the solution
            del scratch
            return types.SimpleNamespace(n_elements=elements, stats={}, buf=kept)

        def render(self, *a, **k):
            film = cl.Buffer(clctx, mf, 5_000)  # noqa: F841 - freed when the render returns
            return super().render(*a, **k)

    doc = run_bench(
        _config(methods=["two-pass", "direct"], devices=["0"], repeat=1, spp=[1], elements=[16, 64]),
        engine=Allocating(),
        reference_fn=lambda c, p: REF,
        peer=False,
    )
    mem = {(r["method"], r["params"]["elements"]): r["memory"] for r in doc["rows"]}
    # solve peak: scratch + kept = 10000 + 100 n; render: kept + film = 100 n + 5000 -> the solve's peak wins
    assert mem[("two-pass", 16)]["device_bytes_peak"] == 10_000 + 1_600
    assert mem[("two-pass", 64)]["device_bytes_peak"] == 10_000 + 6_400
    assert mem[("direct", None)]["device_bytes_peak"] == 5_000
    # everything alive at the peak: both solutions of the repeat are alive while the last renders run
    assert mem[("direct", None)]["live_bytes_peak"] >= 1_600 + 6_400 + 5_000


def test_phase_names():
    assert phase_of("[host] BVH build", "render") == "bvh"
    assert phase_of("formfactor_cosine_rays", "solve") == "form_factors"
    assert phase_of("jacobi_rgb", "render") == "solve"
    assert phase_of("[host] meshing", "solve") == "meshing"
    assert phase_of("render_two_pass", "render") == "render"


# }}}


# {{{ schema


def test_schema_rejects_broken_rows(standin_doc):
    row = standin_doc["rows"][0]
    schema.validate_row(row)
    broken = []
    r = copy.deepcopy(row)
    del r["seconds"]["render"]
    broken.append(r)
    r = copy.deepcopy(row)
    r["error"]["relmse"] = "small"
    broken.append(r)
    r = copy.deepcopy(row)
    r["format_version"] = 99
    broken.append(r)
    r = copy.deepcopy(row)
    r["params"]["spp"] = 0
    broken.append(r)
    r = copy.deepcopy(row)
    r["kind"] = "other"
    broken.append(r)
    r = copy.deepcopy(row)
    r["seconds"]["total"] = float("nan")
    broken.append(r)
    for r in broken:
        with pytest.raises(schema.SchemaError):
            schema.validate_row(r)
    doc = copy.deepcopy(standin_doc)
    doc["format_version"] = 2
    with pytest.raises(schema.SchemaError, match="format_version"):
        schema.validate_document(doc)


def test_schema_agrees_with_jsonschema(standin_doc):
    jsonschema = pytest.importorskip("jsonschema")
    doc = json.loads(json.dumps(standin_doc))
    jsonschema.validate(doc, schema.DOCUMENT_SCHEMA)
    bad = copy.deepcopy(doc["rows"][0])
    bad["memory"]["device_bytes_peak"] = -1
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema.ROW_SCHEMA)
    assert schema.errors(bad, schema.ROW_SCHEMA)


# }}}


# {{{ compare


def _rows_with(base_row, totals, relmses, spp=4):
    rows = []
    for i, (t, e) in enumerate(zip(totals, relmses)):
        r = copy.deepcopy(base_row)
        r["params"].update(spp=spp, seed=i, repeat=i)
        r["seconds"]["total"] = t
        r["error"]["relmse"] = e
        rows.append(r)
    return rows


def test_compare_thresholds_by_hand(standin_doc):
    row = [r for r in standin_doc["rows"] if r["method"] == "direct"][0]
    base = _rows_with(row, [1.0, 1.2, 0.8], [0.10, 0.10, 0.10])  # time std 0.2, error std 0
    th = cmp.Thresholds()
    # time: delta 0.3 < 3 * pooled std (0.2) = 0.6 -> noise; error +4% < 5% floor -> noise
    assert cmp.compare(base, _rows_with(row, [1.3, 1.5, 1.1], [0.104] * 3), th) == []
    # time: delta 1.0 > 0.6 -> slower; error +20% > 5% -> less accurate
    found = cmp.compare(base, _rows_with(row, [2.0, 2.2, 1.8], [0.12] * 3), th)
    assert sorted(f["verdict"] for f in found) == ["less accurate", "slower"]
    assert all(f["regression"] for f in found)
    assert [f["threshold"] for f in found if f["metric"] == "time"][0] == pytest.approx(0.6)
    # single repeats: only the floors apply (10% of 1.0 s)
    assert cmp.compare(_rows_with(row, [1.0], [0.1]), _rows_with(row, [1.09], [0.1]), th) == []
    assert [
        f["verdict"] for f in cmp.compare(_rows_with(row, [1.0], [0.1]), _rows_with(row, [1.11], [0.1]), th)
    ] == ["slower"]
    # faster is reported but is not a regression; non-finite images are
    found = cmp.compare(base, _rows_with(row, [0.2, 0.2, 0.2], [0.1, None, 0.1]), th)
    verdicts = {f["verdict"]: f["regression"] for f in found}
    assert verdicts == {"faster": False, "non-finite pixels": True}


def test_compare_normalized_by_the_peer(standin_doc):
    row = [r for r in standin_doc["rows"] if r["method"] == "direct"][0]
    peer = copy.deepcopy(row)
    peer.update(kind="mitsuba", method="mitsuba-path")
    base = _rows_with(row, [1.0, 1.0, 1.0], [0.1] * 3) + _rows_with(peer, [2.0, 2.0, 2.0], [0.1] * 3)
    # the whole machine 1.5x slower: the peer too
    busy = _rows_with(row, [1.5, 1.5, 1.5], [0.1] * 3) + _rows_with(peer, [3.0, 3.0, 3.0], [0.1] * 3)
    assert cmp.peer_factors(base, busy) == {"cornell_box": pytest.approx(1.5)}
    plain = cmp.compare(base, busy)
    assert sorted((f["key"][0], f["verdict"], f["regression"]) for f in plain) == [
        ("engine", "slower", True),
        ("mitsuba", "slower", False),
    ]  # the peer is listed, never a failure
    normalized = cmp.compare(base, busy, normalize_by_peer=True)
    assert [(f["key"][0], f["regression"]) for f in normalized] == [
        ("mitsuba", False)
    ]  # the engine: not slower
    # the engine 2x slower on a 1.5x busier machine is still flagged after normalisation (1.33x > 10%)
    worse = _rows_with(row, [3.0] * 3, [0.1] * 3) + _rows_with(peer, [3.0] * 3, [0.1] * 3)
    assert ("engine", "slower") in [
        (f["key"][0], f["verdict"]) for f in cmp.compare(base, worse, normalize_by_peer=True)
    ]


def test_compare_identical_document_flags_nothing(standin_doc, tmp_path):
    path = tmp_path / "base.json"
    path.write_text(json.dumps(standin_doc))
    out = tmp_path / "out"
    assert (
        bench_cli.run(
            _args("--from-json", str(path), "--compare", str(path), "-o", str(out), "--no-plots", "--quiet")
        )
        == 0
    )
    assert cmp.compare(standin_doc["rows"], standin_doc["rows"]) == []


def test_compare_flags_a_perturbed_row(standin_doc, tmp_path, capsys):
    base = tmp_path / "base.json"
    base.write_text(json.dumps(standin_doc))
    doc = copy.deepcopy(standin_doc)
    slowed = perturbed = None
    for r in doc["rows"]:
        p = r["params"]
        if r["method"] == "path" and p["spp"] == 4 and r["device"]["spec"] == "0":
            r["seconds"]["total"] += 0.2  # the stand-in rows take ~5 ms: +0.2 s is far beyond their noise
            slowed = cmp.row_key(r)
        if r["method"] == "two-pass" and p["spp"] == 4 and p["elements"] == 64 and r["device"]["spec"] == "0":
            r["error"]["relmse"] *= 3.0
            perturbed = cmp.row_key(r)
    new = tmp_path / "new.json"
    new.write_text(json.dumps(doc))
    rc = bench_cli.run(
        _args(
            "--from-json",
            str(new),
            "--compare",
            str(base),
            "-o",
            str(tmp_path / "o"),
            "--no-plots",
            "--quiet",
        )
    )
    assert rc == 1
    out = capsys.readouterr().out
    assert "REGRESSED" in out and "slower" in out and "less accurate" in out
    found = cmp.compare(standin_doc["rows"], doc["rows"])
    assert {(f["key"], f["verdict"]) for f in found} == {(slowed, "slower"), (perturbed, "less accurate")}


def test_compare_flags_a_slowed_engine_end_to_end(tmp_path):
    cfg = _config(methods=["direct"], devices=["0"], spp=[4], repeat=3)
    base = run_bench(cfg, engine=StandInEngine(sleep=0.01), reference_fn=lambda c, p: REF, peer=False)
    # 30x slower (0.3 s vs 0.01 s per image): beyond any scheduling stall of the baseline's repeats
    slow = run_bench(
        cfg, engine=StandInEngine(sleep=0.01, slow=30.0), reference_fn=lambda c, p: REF, peer=False
    )
    found = cmp.compare(base["rows"], slow["rows"])
    assert [f["verdict"] for f in found] == ["slower"]


def test_compare_refuses_a_bad_baseline(tmp_path, standin_doc):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    good = tmp_path / "good.json"
    good.write_text(json.dumps(standin_doc))
    with pytest.raises(schema.SchemaError, match="not valid JSON"):
        bench_cli.run(
            _args("--from-json", str(good), "--compare", str(bad), "--no-plots", "-o", str(tmp_path))
        )
    eng = StandInEngine()  # a bad baseline is refused before the (long) run starts
    with pytest.raises(schema.SchemaError, match="no such benchmark file"):
        bench_cli.run(
            _args(CORNELL, "--compare", str(tmp_path / "absent.json"), "-o", str(tmp_path)),
            engine=eng,
            reference_fn=lambda c, p: REF,
        )
    assert eng.calls == []


# }}}


# {{{ the command: JSON, summary, plots


def test_cli_writes_json_summary_and_plots(tmp_path):
    out = tmp_path / "res"
    args = _args(
        CORNELL,
        "--methods",
        "direct,two-pass,path",
        "--spp",
        "1,4",
        "--elements",
        "16,64",
        "--devices",
        "0,cpu:split=2",
        "--width",
        str(W),
        "--height",
        str(H),
        "--no-mitsuba",
        "--repeat",
        "2",
        "-o",
        str(out),
        "--quiet",
        "--method-spp",
        "path=1",
        "--denoise",
        "none",
    )
    assert bench_cli.run(args, engine=StandInEngine(), reference_fn=lambda c, p: REF) == 0
    doc = json.loads((out / "bench.json").read_text())
    schema.validate_document(doc)
    # per device config and repeat: direct 2 spp + path 1 spp (--method-spp)
    # + two-pass 2 spp x 2 element counts
    assert len(doc["rows"]) == 2 * 2 * 7
    assert {r["params"]["spp"] for r in doc["rows"] if r["method"] == "path"} == {1}
    pngs = sorted(p.name for p in (out / "plots").glob("*.png"))
    assert "error_vs_time_cornell_box_0.png" in pngs and "error_vs_time_cornell_box_cpu_split_2.png" in pngs
    assert "error_vs_elements_cornell_box_0.png" in pngs
    for p in (out / "plots").glob("*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5000
    md = (out / "summary.md").read_text()
    assert "## cornell_box on `0`" in md and "## cornell_box on `cpu:split=2`" in md
    assert "| method | elements | spp |" in md and "Pareto" in md
    for m in ("direct", "two-pass", "path"):
        assert f"| {m} |" in md
    assert "(plots/error_vs_time_cornell_box_0.png)" in md


def test_scene_sizes(tmp_path):
    glossy = str(ROOT / "scenes" / "cornell_glossy" / "scene.xml")
    seen = {}

    def ref(cfg, path):
        seen[path] = (cfg.width, cfg.height)
        return Reference(_reference_image(cfg.width, cfg.height), None, "given", None, None)

    args = _args(
        CORNELL,
        "cornell_glossy@10x4",
        "--methods",
        "direct",
        "--spp",
        "1",
        "--width",
        str(W),
        "--height",
        str(H),
        "--no-mitsuba",
        "-o",
        str(tmp_path),
        "--quiet",
        "--no-plots",
    )
    assert bench_cli.run(args, engine=StandInEngine(), reference_fn=ref) == 0
    assert seen == {CORNELL: (W, H), glossy: (10, 4)}
    rows = json.loads((tmp_path / "bench.json").read_text())["rows"]
    assert {(r["scene"]["name"], r["params"]["width"], r["params"]["height"]) for r in rows} == {
        ("cornell_box", W, H),
        ("cornell_glossy", 10, 4),
    }
    from radiosity_cl.errors import RadiosityError

    with pytest.raises(RadiosityError, match="WIDTHxHEIGHT"):
        bench_cli.run(_args("cornell_box@12", "-o", str(tmp_path)))


def test_cli_rejects_bad_input(tmp_path):
    from radiosity_cl.errors import RadiosityError

    with pytest.raises(RadiosityError, match="methods"):
        bench_cli.run(_args("--methods", "direct,nope", "-o", str(tmp_path)))
    with pytest.raises(RadiosityError, match="spp"):
        bench_cli.run(_args("--spp", "1,x", "-o", str(tmp_path)))
    with pytest.raises(RadiosityError, match="no such file"):
        bench_cli.run(_args(str(tmp_path / "missing.xml"), "-o", str(tmp_path)))


def test_mitsuba_peer_rows(tmp_path):
    pytest.importorskip("mitsuba")
    cfg = _config(
        methods=["direct"], devices=["0"], spp=[1], repeat=1, mitsuba_spp=[1, 4], width=16, height=12
    )
    ref = Reference(np.full((12, 16, 3), 0.1, np.float32), None, "given", None, None)
    doc = run_bench(cfg, engine=StandInEngine(), reference_fn=lambda c, p: ref, peer=None)
    peer = [r for r in doc["rows"] if r["kind"] == "mitsuba"]
    assert [r["params"]["spp"] for r in peer] == [1, 4]
    assert all(r["seconds"]["total"] > 0 and r["error"]["relmse"] is not None for r in peer)
    assert peer[0]["device"]["spec"] == "mitsuba:scalar_rgb"


# }}}


# {{{ the real engine on the Cornell box (tiny)


@pytest.mark.slow  # ~25 s on a clean machine (kernel builds); tests/test_benchmarks_smoke.py runs the engine
@pytest.mark.skipif(not engine_available()[0], reason=f"engine not importable yet: {engine_available()[1]}")
def test_real_engine_tiny_cornell_bench(tmp_path, monkeypatch):
    pytest.importorskip("mitsuba")
    from radiosity_cl.bench import references

    monkeypatch.setattr(references, "cache_root", lambda: tmp_path / "refs")
    out = tmp_path / "res"
    # the bench pipeline end to end (one method of each kind: no solution, shared solution, path; each
    # method's own correctness is tested by the render tests)
    args = _args(
        CORNELL,
        "--methods",
        "direct,two-pass,path",
        "--spp",
        "1,2",
        "--elements",
        "32,128",
        "--width",
        "16",
        "--height",
        "16",
        "--mitsuba-spp",
        "1,4",
        "--reference-spp",
        "64",
        "--rays-per-element",
        "64",
        "-o",
        str(out),
        "--quiet",
    )
    assert bench_cli.run(args) == 0
    doc = json.loads((out / "bench.json").read_text())
    schema.validate_document(doc)
    methods = {r["method"] for r in doc["rows"]}
    # path also gets denoised rows by default where pyoidn is installed (a test extra)
    from radiosity_cl.render import denoise

    dn = {"path+denoise"} if denoise.available()[0] else set()
    assert methods == {"direct", "two-pass", "path", "mitsuba-path"} | dn
    tp = [r for r in doc["rows"] if r["method"] == "two-pass"]
    # the bench's default first pass is the engine's: stochastic Jacobi, whose rays are timed in its
    # solve (it has no form-factor phase)
    from radiosity_cl.radiosity import DEFAULT_SOLVER

    assert {r["params"]["solver"] for r in tp} == {DEFAULT_SOLVER} == {"stochastic"}
    assert all(r["seconds"]["solve"] > 0 and r["rays_per_s"] for r in tp)
    assert {r["elements_actual"] is not None for r in tp} == {True}
    assert {r["reference"]["source"] for r in doc["rows"]} == {"mitsuba"}  # none at 16x16: made and cached
    for r in doc["rows"]:
        assert r["error"]["relmse"] is not None and r["seconds"]["total"] > 0
    assert (out / "summary.md").is_file() and list((out / "plots").glob("error_vs_time_*.png"))


# }}}


# {{{ references


def _write_reference(folder, name, mean, var, **meta):
    import OpenEXR

    hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(hdr, {"RGB": mean.astype(np.float32)}).write(str(folder / f"{name}.exr"))
    OpenEXR.File(hdr, {"RGB": var.astype(np.float32)}).write(str(folder / f"{name}.var.exr"))
    meta.update(files={"mean": f"{name}.exr", "variance_of_mean": f"{name}.var.exr"})
    (folder / f"{name}.json").write_text(json.dumps(meta))


def test_reference_files_are_matched_by_scene_size_and_depth(tmp_path):
    from radiosity_cl.bench.references import find_reference_file

    full, direct, other = np.full((H, W, 3), 0.5), np.full((H, W, 3), 0.25), np.full((H, W, 3), 0.9)
    var = np.full((H, W, 3), 1e-4)
    _write_reference(
        tmp_path,
        "cornell_box_full",
        full,
        var,
        scene="scenes/cornell_box/scene.xml",
        width=W,
        height=H,
        spp=64,
        runs=4,
        max_depth=-1,
    )
    # more samples, but direct lighting only: must never be taken for the full reference
    _write_reference(
        tmp_path,
        "cornell_box_direct",
        direct,
        var,
        scene="scenes/cornell_box/scene.xml",
        width=W,
        height=H,
        spp=1024,
        runs=16,
        max_depth=2,
    )
    _write_reference(
        tmp_path,
        "cornell_box_big",
        other,
        var,
        scene="scenes/cornell_box/scene.xml",
        width=2 * W,
        height=2 * H,
        spp=4096,
        runs=16,
        max_depth=-1,
    )
    _write_reference(
        tmp_path,
        "glossy",
        other,
        var,
        scene="scenes/cornell_glossy/scene.xml",
        width=W,
        height=H,
        spp=4096,
        runs=16,
        max_depth=-1,
    )
    ref = find_reference_file(CORNELL, W, H, dirs=[tmp_path])
    assert ref.spp == 256 and ref.source == "file" and ref.path.endswith("cornell_box_full.exr")
    np.testing.assert_array_equal(ref.mean, full.astype(np.float32))
    np.testing.assert_array_equal(ref.variance, var.astype(np.float32))
    assert find_reference_file(CORNELL, W, H, dirs=[tmp_path], max_depth=2).path.endswith(
        "cornell_box_direct.exr"
    )
    assert find_reference_file(CORNELL, W + 1, H, dirs=[tmp_path]) is None


# }}}


# {{{ device figures from the stage benchmarks


def test_device_figures_are_collected_and_failures_recorded(tmp_path, monkeypatch):
    from radiosity_cl.bench import device_figures as dfg

    ok = tmp_path / "ok.py"
    ok.write_text(
        "import json, sys\n"
        "p = sys.argv[sys.argv.index('--json') + 1]\n"
        "json.dump({'bandwidth': {'jacobi_gbs': 2.0, 'triad_gbs': 8.0, 'ratio': 0.25, 'iterations': 9}},"
        " open(p, 'w'))\n"
    )
    bad = tmp_path / "bad.py"
    bad.write_text("raise SystemExit('no device here')\n")
    monkeypatch.setattr(dfg, "ROOT", tmp_path)
    figs = dfg.run_scripts(scripts={"ok": ("ok.py", []), "bad": ("bad.py", []), "absent": ("absent.py", [])})
    assert set(figs) == {"ok", "bad"}
    assert figs["ok"]["result"]["bandwidth"]["ratio"] == 0.25
    assert "no device here" in figs["bad"]["error"]
    md = "\n".join(dfg.markdown(figs))
    assert "| 0.25x |" in md and "jacobi_gbs 2" in md and "triad_gbs 8" in md
    assert "9.00x" not in md  # 'iterations' is not a ratio
    assert "not measured: exit 1: no device here" in md


# }}}


def test_flip_column_when_asked():
    from radiosity_cl.bench import metrics

    doc = run_bench(
        _config(methods=["direct"], devices=["0"], spp=[4], repeat=1, flip=True),
        engine=StandInEngine(),
        reference_fn=lambda c, p: REF,
        peer=False,
    )
    (row,) = doc["rows"]
    if metrics.flip_available():
        assert 0 < row["error"]["flip"] < 1
    else:
        assert row["error"]["flip"] is None


def test_radiosity_bandwidth_benchmark_runs_and_its_json_matches_its_print(tmp_path):
    """benchmarks/radiosity.py section 2 at a tiny size: exits 0, prints the ratio lines, and its JSON
    holds the figures it printed (the README quotes both)."""
    import json
    import subprocess
    import sys

    from tests.conftest import ROOT

    js = tmp_path / "bw.json"
    r = subprocess.run(
        [
            sys.executable,
            str(ROOT / "benchmarks" / "radiosity.py"),
            "--sections",
            "bandwidth",
            "--bw-elements",
            "300",
            "--bw-rays",
            "64",
            "--repeat",
            "1",
            "--json",
            str(js),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    b = json.loads(js.read_text())["bandwidth"]
    for key in (
        "ratio",
        "paired_ratio_median",
        "x_in_l1_ratio",
        "stream_only_ratio",
        "sweep_ms",
        "triad_gbs",
    ):
        assert np.isfinite(b[key]) and b[key] > 0, key
    assert b["paired_ratio_q25"] <= b["paired_ratio_median"] <= b["paired_ratio_q75"]
    assert f"ratio sweep / triad, back-to-back medians: {b['ratio']:.2f}x" in r.stdout
    assert f"median {b['paired_ratio_median']:.2f}x" in r.stdout
    assert b["column_bytes"] in (2, 4)
    assert b["stored_entries"] >= b["nnz"] and b["stored_values"] >= b["nnz"] - b["class_entries"] >= 0
    assert b["device_f_bytes"] >= b["column_bytes"] * b["stored_entries"] + 4 * b["stored_values"]
    assert b["class_entries"] > b["nnz"] // 2  # a Monte Carlo F: most entries are c / K with c = 1, 2
    assert f"{b['class_entries'] / b['nnz']:.1%} of the entries as columns only" in r.stdout
    # F as stored, the partials written and read, the packed X (12 bytes per element) read and written
    assert b["moved_bytes"] >= b["device_f_bytes"] + 2 * b["partial_bytes"] + 2 * 12 * b["elements"]
    assert f"{b['moved_ratio']:.2f}x triad (paired median {b['paired_moved_ratio_median']:.2f}x)" in r.stdout


def test_the_grid_on_a_dask_cluster_gives_the_local_rows():
    """``bench --scheduler``: the grid's cells as Dask tasks on a two-worker LocalCluster (worker
    threads in this process, so the stand-in engine needs no import on a worker) give the rows of
    the local run in the same order: the same cells, parameters and errors (the stand-in's images
    are a function of seed, spp, elements and method), every row validated, each one's device
    naming the worker that ran it; both workers took cells."""
    distributed = pytest.importorskip("distributed")
    cfg = _config(devices=["0", "cpu:split=2", "1"], repeat=1)
    local = run_bench(cfg, engine=StandInEngine(), reference_fn=lambda c, p: REF, peer=False)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
    ) as lc:
        with distributed.Client(lc, set_as_default=False) as client:
            doc = run_bench(
                cfg, engine=StandInEngine(), reference_fn=lambda c, p: REF, peer=False, scheduler=client
            )
            workers = set(client.nthreads())
    schema.validate_document(doc, "cluster run")

    def key(r):
        p = r["params"]
        return (r["scene"]["name"], r["device"]["spec"], r["method"], p["spp"], p["elements"], p["seed"])

    assert [key(r) for r in doc["rows"]] == [key(r) for r in local["rows"]]
    for a, b in zip(local["rows"], doc["rows"]):
        assert a["error"] == b["error"] and a["device"]["name"] == b["device"]["name"]
        assert b["device"]["worker"] in workers and "worker" not in a["device"]
    assert {r["device"]["worker"] for r in doc["rows"]} == workers  # both workers ran cells
    assert doc["cluster"]["workers"] == sorted(workers) and not doc["failures"]


def test_bench_unreachable_scheduler_is_one_line_exit_2(tmp_path):
    import os
    import subprocess
    import sys

    pytest.importorskip("distributed")
    r = subprocess.run(
        [sys.executable, "-m", "radiosity_cl.cli", "bench", "--quick", "--no-mitsuba", "-o", str(tmp_path)]
        + ["--scheduler", "tcp://127.0.0.1:9", "--quiet"],
        capture_output=True,
        text=True,
        env=dict(os.environ, DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT="2s"),
        timeout=120,
    )
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot reach the Dask scheduler" in lines[0], r.stderr
    assert not (tmp_path / "bench.json").exists()


def test_scene_fingerprint_ignores_bytecode_caches_but_not_textures(tmp_path):
    from radiosity_cl.bench.references import scene_fingerprint

    xml = tmp_path / "scene.xml"
    xml.write_text("<scene version='3.0.0'/>")
    (tmp_path / "textures").mkdir()
    (tmp_path / "textures" / "wood.png").write_bytes(b"x" * 10)
    before = scene_fingerprint(xml)
    # a converter imported by a test leaves byte code beside the scene: the scene is the same
    (tmp_path / "__pycache__").mkdir()
    (tmp_path / "__pycache__" / "convert.cpython-311.pyc").write_bytes(b"y" * 7)
    (tmp_path / ".hidden").write_text("z")
    assert scene_fingerprint(xml) == before
    # a texture that changes size is a different scene
    (tmp_path / "textures" / "wood.png").write_bytes(b"x" * 11)
    assert scene_fingerprint(xml) != before
