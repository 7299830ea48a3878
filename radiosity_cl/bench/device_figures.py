"""Device figures beside the engine's: the other benchmarks' ratios, run in the same bench run.

Why: an engine number (Mrays/s, Jacobi GB/s, gather GFLOP/s) means little on a shared CPU without
the device's own figure measured in the same run (embreex on the same rays, a STREAM triad, an FMA
peak). Those measurements live in ``benchmarks/*.py`` (owned by the engineers of each stage); the
bench calls whichever exist, small, in subprocesses with a time limit, and embeds their JSON under
the document's ``device_figures``. Nothing depends on them: a script that is missing, fails or
times out is recorded as such and the bench goes on. The test suite runs the same scripts through
:func:`run_scripts` with ``smoke=True, strict=True`` (each script's ``--smoke`` sizes; any failure
raises), so a refactor that breaks one fails the tests instead of leaving a note in a bench document.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

#: script -> small arguments (seconds, not minutes, on a 2-core machine).
SCRIPTS = {
    "rays": ("benchmarks/rays.py", ["--rays", "200000", "--repeat", "2", "--scenes", "cornell"]),
    "radiosity": (
        "benchmarks/radiosity.py",
        ["--elements", "1000", "--repeat", "2", "--bw-elements", "8000", "--bw-rays", "512"],
    ),
    "gather": ("benchmarks/gather.py", ["--repeat", "2"]),
    "devices": (
        "benchmarks/devices.py",
        ["--width", "64", "--height", "64", "--spp", "4", "--elements", "400", "--repeat", "2"],
    ),
}


class ScriptError(RuntimeError):
    """A stage benchmark that is missing, failed, timed out or wrote no readable JSON (strict runs)."""


def run_scripts(
    device: str | None = None, timeout: float = 300.0, scripts=None, smoke: bool = False, strict: bool = False
) -> dict:
    """name -> {script, args, result} or {script, error} for each script of *scripts* (default SCRIPTS).

    smoke: run each with its own ``--smoke`` (tiny sizes) instead of the small arguments, and keep
    what it printed under "stdout". strict: raise :class:`ScriptError` on the first script that is
    missing or fails, with the end of its output, instead of recording it."""
    out = {}
    for name, (rel, args) in (scripts or SCRIPTS).items():
        path = ROOT / rel
        if smoke:
            args = ["--smoke"]
        if not path.is_file():
            if strict:
                raise ScriptError(f"{rel}: no such script")
            continue
        with tempfile.TemporaryDirectory() as tmp:
            js = Path(tmp) / "out.json"
            cmd = [sys.executable, str(path), *args, "--json", str(js)] + (
                ["--device", device] if device else []
            )
            proc = None
            try:
                proc = subprocess.run(
                    cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout, env=dict(os.environ)
                )
            except subprocess.TimeoutExpired:
                out[name] = dict(script=rel, error=f"timed out after {timeout:.0f} s")
            else:
                if proc.returncode != 0 or not js.is_file():
                    tail = (proc.stderr or proc.stdout or "").strip().splitlines()[-1:] or [""]
                    out[name] = dict(script=rel, error=f"exit {proc.returncode}: {tail[0][:300]}")
                else:
                    try:
                        out[name] = dict(script=rel, args=args, result=json.loads(js.read_text()))
                    except ValueError as exc:
                        out[name] = dict(script=rel, error=f"unreadable JSON: {exc}")
                if smoke:
                    out[name]["stdout"] = proc.stdout
            if strict and "error" in out[name]:
                detail = "" if proc is None else "\n" + (proc.stderr or proc.stdout or "")[-3000:]
                raise ScriptError(f"{rel} {' '.join(args)}: {out[name]['error']}{detail}")
    return out


def _ratios(obj, prefix=""):
    """(path, value, sibling numbers) of every numeric 'ratio' entry in a nested JSON result."""
    found = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            p = f"{prefix}.{k}" if prefix else str(k)
            key = str(k).lower()
            is_ratio = (
                key == "ratio"
                or key.startswith("ratio_")
                or key.endswith("_ratio")  # not "iterations"
                or key == "of_peak"
            )
            if is_ratio and isinstance(v, (int, float)) and not isinstance(v, bool):
                sib = {
                    kk: vv
                    for kk, vv in obj.items()
                    if isinstance(vv, (int, float, str)) and kk != k and not isinstance(vv, bool)
                }
                found.append((p, float(v), sib))
            else:
                found.extend(_ratios(v, p))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            found.extend(_ratios(v, f"{prefix}[{i}]"))
    return found


def markdown(figures: dict) -> list[str]:
    if not figures:
        return []
    lines = [
        "## Device figures beside the engine's (same run)",
        "",
        "Measured by the stage benchmarks (`benchmarks/*.py`, small settings), engine kernel / device "
        "reference on the same work:",
        "",
        "| script | what | engine | reference | ratio |",
        "|---|---|---:|---:|---:|",
    ]
    for name, fig in figures.items():
        if "error" in fig:
            lines.append(f"| `{fig['script']}` | not measured: {fig['error']} | | | |")
            continue
        top = fig["result"] if isinstance(fig["result"], dict) else {}
        for path, ratio, sib in _ratios(fig["result"]):
            if "per_cpu" in path:
                continue
            what = (
                " ".join(
                    str(sib[k]) for k in ("scene", "rays", "kernel", "name") if isinstance(sib.get(k), str)
                )
                or path
            )
            eng = next(
                (
                    f"{k} {v:.3g}"
                    for k, v in sib.items()
                    if isinstance(v, float)
                    and any(w in k for w in ("device_mrays", "jacobi_gbs", "gflops", "engine"))
                ),
                "",
            )
            ref = next(
                (
                    f"{k} {v:.3g}"
                    for k, v in sib.items()
                    if isinstance(v, float)
                    and any(w in k for w in ("embreex_mrays", "triad_gbs", "peak", "reference"))
                ),
                "",
            )
            if path.endswith("of_peak") and isinstance(top.get("peak_gflops"), (int, float)):
                ref = f"FMA peak {top['peak_gflops']:.3g} GFLOP/s"
                eng = f"gather {sib.get('gflops', 0):.3g} GFLOP/s"
            if not eng and "rays" in path and isinstance(fig["result"].get("rays"), dict):
                r = fig["result"]["rays"]
                eng, ref = (
                    f"device_mrays {r.get('device_mrays', 0):.3g}",
                    f"embreex_mrays {r.get('embreex_mrays', 0):.3g}",
                )
            lines.append(f"| `{fig['script']}` | {what} | {eng} | {ref} | {ratio:.2f}x |")
        res = fig["result"]
        if name == "radiosity" and isinstance(res.get("rays"), dict) and "ratio" not in res["rays"]:
            r = res["rays"]
            if r.get("device_mrays") and r.get("embreex_mrays"):
                lines.append(
                    f"| `{fig['script']}` | form-factor rays, {r.get('elements')} elements | "
                    f"{r['device_mrays']:.3g} Mrays/s | embreex {r['embreex_mrays']:.3g} Mrays/s | "
                    f"{r['device_mrays'] / r['embreex_mrays']:.2f}x |"
                )
    lines.append("")
    return lines
