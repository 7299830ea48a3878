"""``--compare``: what got slower or less accurate than a baseline, beyond the noise of repeats.

Why: a benchmark that only prints numbers cannot guard anything; this turns two runs into a
verdict. Rows are grouped by their configuration (kind, scene, device name and spec, method,
size, spp, elements, shadow rays, rays per element, solver); the repeats of a group (``--repeat
N``, seeds seed..seed+N-1) give a mean and a per-run standard deviation for the wall time
(``seconds.total``) and for relMSE.

A group REGRESSED when, for time t or error e (means over its repeats),

    t_new - t_base > max(k * s_t, time_floor * t_base, time_abs)        "slower"
    e_new - e_base > max(k * s_e, error_floor * e_base)                  "less accurate"

where s = sqrt((s_base^2 + s_new^2) / 2) is the pooled per-run standard deviation of the two
runs (0 with a single repeat, so that the floors alone apply), k = 3, time_floor = 0.10,
time_abs = 5 ms, error_floor = 0.05 by default. The per-run spread, not the standard error of
the mean, is used on purpose: timing noise on a shared machine comes from drift and outliers
more than from independent Gaussian scatter, and a gate that cries wolf gets ignored. A group
whose new image has non-finite pixels (relMSE null) where the baseline's had none regressed.
Improvements beyond the same thresholds are listed too, but are not failures. Groups present
on only one side are listed and are not failures. Changes of the Mitsuba peer's rows are listed
apart and never fail a run: its code is not ours, so they describe the machine (a slower peer
means a busier machine).

``--normalize-by-peer``: the Mitsuba peer's code is the same in both runs, so the median of its
new/base time ratios for a scene says how much slower the machine itself was; the new run's
engine times for that scene are divided by it before the test above (the peer's own rows are
compared as measured). On a shared machine this separates "the machine was busier" from "the
engine got slower"; it assumes the load slowed both renderers alike, so it is off by default.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

from .schema import SchemaError, validate_document


@dataclasses.dataclass
class Thresholds:
    k: float = 3.0
    time_floor: float = 0.10
    time_abs: float = 0.005
    error_floor: float = 0.05


def _fmt(v):
    return "n/a" if v is None else f"{v:.4g}"


def row_key(row: dict) -> tuple:
    p = row["params"]
    return (
        row["kind"],
        row["scene"]["name"],
        row["device"]["name"],
        row["device"]["spec"],
        row["method"],
        p["width"],
        p["height"],
        p["spp"],
        p.get("elements"),
        p.get("shadow_rays"),
        p.get("rays_per_element"),
        p.get("solver"),
    )


def key_label(key: tuple) -> str:
    kind, scene, dev_name, spec, method, w, h, spp, elements, shadow, rpe, solver = key
    s = f"{scene} | {spec} | {method} {w}x{h} spp={spp}"
    if elements is not None:
        s += f" elements={elements}"
    if shadow is not None:
        s += f" shadow={shadow}"
    if rpe is not None:
        s += f" rays/el={rpe}"
    return s


def mean_std(values) -> tuple[float | None, float, int]:
    vals = [float(v) for v in values if v is not None]
    if not vals:
        return None, 0.0, 0
    m = sum(vals) / len(vals)
    if len(vals) < 2:
        return m, 0.0, len(vals)
    return m, math.sqrt(sum((v - m) ** 2 for v in vals) / (len(vals) - 1)), len(vals)


def group_rows(rows) -> dict[tuple, list[dict]]:
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault(row_key(row), []).append(row)
    return groups


def summarize(rows) -> dict:
    """Mean/std/n of time and error of a group of repeated rows, and whether any was non-finite."""
    t = mean_std(r["seconds"]["total"] for r in rows)
    e = mean_std(r["error"]["relmse"] for r in rows)
    return dict(time=t, error=e, nonfinite=any(r["error"]["relmse"] is None for r in rows), n=len(rows))


def _verdict(base, new, floor, k, abs_floor=0.0):
    (mb, sb, _), (mn, sn, _) = base, new
    if mb is None or mn is None:
        return None, None
    pooled = math.sqrt((sb * sb + sn * sn) / 2)
    threshold = max(k * pooled, floor * abs(mb), abs_floor)
    delta = mn - mb
    if delta > threshold:
        return "worse", threshold
    if -delta > threshold:
        return "better", threshold
    return "same", threshold


def peer_factors(base_rows, new_rows) -> dict[str, float]:
    """Per scene: the median over spp levels of the Mitsuba peer's new/base time ratio.

    The peer's code did not change between the runs, so its ratio measures how much slower the
    machine itself was (load, clocks); ``--normalize-by-peer`` divides engine times by it."""
    base, new = group_rows(base_rows), group_rows(new_rows)
    ratios: dict[str, list[float]] = {}
    for key, rows in new.items():
        if key[0] != "mitsuba" or key not in base:
            continue
        tb, tn = summarize(base[key])["time"][0], summarize(rows)["time"][0]
        if tb and tn:
            ratios.setdefault(key[1], []).append(tn / tb)
    out = {}
    for scene, vals in ratios.items():
        vals.sort()
        mid = len(vals) // 2
        out[scene] = vals[mid] if len(vals) % 2 else 0.5 * (vals[mid - 1] + vals[mid])
    return out


def _scaled(rows, factor):
    out = []
    for r in rows:
        r = dict(r, seconds=dict(r["seconds"], total=r["seconds"]["total"] / factor))
        out.append(r)
    return out


def compare(base_rows, new_rows, th: Thresholds | None = None, normalize_by_peer: bool = False) -> list[dict]:
    """Findings, one per (group, metric) that changed beyond noise, plus missing/new groups.

    With *normalize_by_peer*, the new run's engine times of a scene are divided by that scene's
    :func:`peer_factors` ratio before comparing (a machine twice as busy is not a regression)."""
    th = th or Thresholds()
    if normalize_by_peer:
        factors = peer_factors(base_rows, new_rows)
        new_rows = [
            (
                _scaled([r], factors[r["scene"]["name"]])[0]
                if r["kind"] == "engine" and factors.get(r["scene"]["name"])
                else r
            )
            for r in new_rows
        ]
    base, new = group_rows(base_rows), group_rows(new_rows)
    findings = []
    for key in sorted(set(base) | set(new), key=lambda k: tuple(str(x) for x in k)):
        if key not in new:
            findings.append(dict(key=key, metric="group", verdict="missing", regression=False))
            continue
        if key not in base:
            findings.append(dict(key=key, metric="group", verdict="new", regression=False))
            continue
        sb, sn = summarize(base[key]), summarize(new[key])
        if sn["nonfinite"] and not sb["nonfinite"] and key[0] != "mitsuba":
            findings.append(
                dict(
                    key=key,
                    metric="error",
                    verdict="non-finite pixels",
                    regression=True,
                    base=sb["error"],
                    new=sn["error"],
                    threshold=None,
                )
            )
        for metric, floor, abs_floor, worse, better in (
            ("time", th.time_floor, th.time_abs, "slower", "faster"),
            ("error", th.error_floor, 0.0, "less accurate", "more accurate"),
        ):
            verdict, threshold = _verdict(sb[metric], sn[metric], floor, th.k, abs_floor)
            if verdict in ("worse", "better"):
                # the peer is not our code: its changes describe the machine (or Mitsuba), never fail a run
                findings.append(
                    dict(
                        key=key,
                        metric=metric,
                        verdict=worse if verdict == "worse" else better,
                        regression=verdict == "worse" and key[0] != "mitsuba",
                        base=sb[metric],
                        new=sn[metric],
                        threshold=threshold,
                    )
                )
    return findings


def format_findings(findings, th: Thresholds) -> str:
    lines = [
        f"compare: thresholds k={th.k:g} x pooled per-run std, time floor {th.time_floor:.0%} "
        f"(min {th.time_abs * 1e3:g} ms), error floor {th.error_floor:.0%}"
    ]
    regress = [f for f in findings if f["regression"]]
    for title, items in (
        ("REGRESSED", regress),
        (
            "the Mitsuba peer changed (the machine, not the engine; not a failure)",
            [f for f in findings if f["key"][0] == "mitsuba" and f["metric"] != "group"],
        ),
        (
            "improved",
            [f for f in findings if f["verdict"] in ("faster", "more accurate") and f["key"][0] != "mitsuba"],
        ),
        ("only in baseline", [f for f in findings if f["verdict"] == "missing"]),
        ("only in new run", [f for f in findings if f["verdict"] == "new"]),
    ):
        if not items:
            continue
        lines.append(f"{title}:")
        for f in items:
            label = key_label(f["key"])
            if f["metric"] == "group":
                lines.append(f"  {label}")
                continue
            (mb, sb, nb), (mn, sn, nn) = f["base"], f["new"]
            unit = " s" if f["metric"] == "time" else ""
            ratio = f" ({mn / mb:.2f}x)" if mb and mn is not None else ""
            thr = f", threshold {f['threshold']:.3g}{unit}" if f.get("threshold") is not None else ""
            lines.append(
                f"  {f['verdict']:<14} {label}: {_fmt(mb)}±{sb:.2g}{unit} (n={nb}) -> "
                f"{_fmt(mn)}±{sn:.2g}{unit} (n={nn}){ratio}{thr}"
            )
    if not regress:
        lines.append("no regressions beyond noise")
    return "\n".join(lines)


def load_document(path) -> dict:
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise SchemaError(f"{path}: no such benchmark file") from None
    except ValueError as exc:
        raise SchemaError(f"{path}: not valid JSON ({exc})") from None
    validate_document(doc, str(path))
    return doc
