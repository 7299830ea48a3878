"""The scripts in benchmarks/ still run: each one's ``--smoke`` mode (tiny sizes, seconds), in a
subprocess, as ``radiosity-cl bench --device-figures`` calls them, but strict: a script that fails
fails here (the bench itself only records the failure and goes on).

What is checked is that a script runs to the end and prints what its README sections quote (the
ratio lines, the same figures as its JSON), not the figures themselves: at these sizes they mean
nothing. Nothing may be written into the checkout.
"""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest

from radiosity_cl.bench import device_figures as dfg
from tests.conftest import ROOT

pytest.importorskip("embreex")


def _checkout_state():
    """Untracked and modified files of the checkout (None outside a git work tree)."""
    try:
        r = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=all"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    return r.stdout if r.returncode == 0 else None


def _x(v):
    """A ratio as the scripts print it."""
    return f"{v:.2f}x"


def _check_rays(res, out):
    rows = res["results"]
    assert [r["rays"] for r in rows] == ["camera", "shadow", "cosine"]
    for r in rows:
        assert r["device_mrays"] > 0 and r["embreex_mrays"] > 0
        line = next(ln for ln in out.splitlines() if ln.startswith(r["rays"] + " "))
        assert f"{r['ratio']:>5.2f}x |" in line and f"{r['ratio_per_cpu']:>5.2f}x |" in line, line


def _check_radiosity(res, out):
    r, b, (p,) = res["rays"], res["bandwidth"], res["pass"]
    assert f"ratio device / embreex: {_x(r['device_mrays'] / r['embreex_mrays'])}" in out
    assert r["element_hit_histograms_agree"] > 0.99  # the two tracers, the same rays
    assert f"ratio sweep / triad, back-to-back medians: {_x(b['ratio'])}" in out
    assert f"median {_x(b['paired_ratio_median'])}" in out
    assert p["elements"] > 0 and p["iterations"] > 0 and np.isfinite(p["rel_error_indirect"])
    assert re.search(rf"^\| {p['target']} \| {p['elements']} \| ", out, re.M)


def _check_gather(res, out):
    for w in (8, 16):
        assert f"GATHER_W={w:2d}" in out and f"= {res[f'w{w}']['of_peak']:.2f} x peak" in out
    v = res["visibility"]
    assert v["rays"] > 0 and f"visibility costs {v['cost_ratio']:.0f} x" in out


def _check_devices(res, out):
    (m,) = res["modes"]
    n = m["devices"]
    rows = [("render", "render"), ("radiosity jacobi", "solve"), ("radiosity stochastic", "solve_stochastic")]
    for what, key in rows + [("jacobi's tracing", "trace")]:
        line = next(ln for ln in out.splitlines() if ln.startswith(f"{m['mode']:<9} {what:<20} "))
        assert f"speed-up {m[f'{key}_speedup_ratio']:.2f}x" in line, line
    assert m["images_identical"] and f"images of 1 and {n} devices bit-identical: yes" in out
    for sv in ("jacobi", "stochastic"):
        assert m["solutions_identical"][sv]
        assert f"{sv} solutions of 1 and {n} devices bit-identical: yes" in out
    assert len(res["consistency"]) == n and all(r["bit_identical"] for r in res["consistency"])
    assert "load average" in out and "load average after" in out
    assert f"do {res['scheduler_ceiling']:.2f}x the work of one" in out


CHECKS = {
    "rays": _check_rays,
    "radiosity": _check_radiosity,
    "gather": _check_gather,
    "devices": _check_devices,
}


def test_every_device_figure_script_has_a_check():
    assert set(CHECKS) == set(dfg.SCRIPTS)


@pytest.mark.parametrize("name", sorted(dfg.SCRIPTS))
def test_stage_benchmark_smoke(name):
    before = _checkout_state()
    figs = dfg.run_scripts(scripts={name: dfg.SCRIPTS[name]}, smoke=True, strict=True, timeout=300)
    fig = figs[name]
    ratios = dfg._ratios(fig["result"])
    assert ratios and all(np.isfinite(v) and v > 0 for _, v, _ in ratios), ratios
    CHECKS[name](fig["result"], fig["stdout"])
    # the bench's summary table of what it embeds: a row per ratio, none "not measured"
    rows = [ln for ln in dfg.markdown(figs) if ln.startswith(f"| `{dfg.SCRIPTS[name][0]}` |")]
    assert rows and not any("not measured" in ln for ln in rows)
    assert _checkout_state() == before


def test_make_references_smoke():
    before = _checkout_state()
    r = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "make_references.py"), "--smoke"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert (
        "smoke: read back 16x16, mean RGB / JSON's image_mean_rgb = 1.000000x 1.000000x 1.000000x" in r.stdout
    ), r.stdout
    assert _checkout_state() == before


def test_strict_runs_raise_on_a_broken_or_missing_script(tmp_path, monkeypatch):
    (tmp_path / "bad.py").write_text(
        "import sys\nprint('half way', file=sys.stderr)\nraise AttributeError('no attribute _kernel')\n"
    )
    (tmp_path / "nojson.py").write_text("print('ratio 1.00x')\n")
    monkeypatch.setattr(dfg, "ROOT", tmp_path)
    with pytest.raises(dfg.ScriptError, match=r"(?s)bad\.py --smoke: exit 1.*half way.*_kernel"):
        dfg.run_scripts(scripts={"bad": ("bad.py", [])}, smoke=True, strict=True)
    with pytest.raises(dfg.ScriptError, match="nojson.py --smoke: exit 0"):
        dfg.run_scripts(scripts={"nojson": ("nojson.py", [])}, smoke=True, strict=True)
    with pytest.raises(dfg.ScriptError, match="absent.py: no such script"):
        dfg.run_scripts(scripts={"absent": ("absent.py", [])}, strict=True)
    # not strict (the bench): recorded, the run goes on
    figs = dfg.run_scripts(scripts={"bad": ("bad.py", []), "nojson": ("nojson.py", [])})
    assert "_kernel" in figs["bad"]["error"] and "exit 0" in figs["nojson"]["error"]


def test_radiosity_importance_section_smoke(tmp_path):
    """benchmarks/radiosity.py's view-importance section (not among the device figures' sections)."""
    js = tmp_path / "vi.json"
    r = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "radiosity.py"), "--smoke", "--sections", "importance"]
        + ["--json", str(js)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    import json

    (res,) = json.loads(js.read_text())["importance"]
    modes = {row["floor"] for row in res["rows"]}
    assert None in modes and len(modes) >= 2
    for row in res["rows"]:
        assert np.isfinite(row["err"]) and row["err"] > 0 and row["rays"] > 0
        mode = "power" if row["floor"] is None else f"view, floor {row['floor']:g}"
        assert f"| {res['scene']} | {res['elements']} | " in r.stdout and f"| {mode} |" in r.stdout
        assert f"{row['efficiency_ratio']:.2f}x | {row['efficiency_ratio_rays']:.2f}x |" in r.stdout
