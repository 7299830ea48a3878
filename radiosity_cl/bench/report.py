"""Markdown summary and matplotlib PNG plots of a benchmark document.

Why: the question the benchmark answers ("which method gives the least error for the time I
have, on my scene and device?") is read off a log-log error/time plot and a Pareto table,
not off raw JSON. Everything here is computed from the rows alone, so a committed JSON can
be re-reported (``radiosity-cl bench --from-json FILE``).

Per scene and device: ``error_vs_time_<scene>_<device>.png`` (relMSE against wall seconds,
one curve per method, radiosity methods one curve per element count, Mitsuba 3 as the peer
curve) and, when radiosity methods ran at several element counts,
``error_vs_elements_<scene>_<device>.png`` (relMSE against element count at the largest spp) and,
with a Mitsuba curve, ``equal_time_<scene>_<device>.png`` (the equal-time ratio per method against
the time budget; :func:`equal_time`).
"""

from __future__ import annotations

import re
from pathlib import Path

from ..render import methods as _methods
from .compare import group_rows, mean_std

#: the peer renderer's rows come after the engine's methods
PEER_METHODS = ("mitsuba-path",)
#: the label of a method's denoised rows (bench --denoise)
DENOISE_SUFFIX = "+denoise"

METHOD_COLORS = {
    **{m.name: m.color for m in _methods.ALL},
    **{m.name + DENOISE_SUFFIX: m.color for m in _methods.ALL},  # dashed, beside the method's own curve
    "mitsuba-path": "black",
}
_LINESTYLES = ("-", "--", ":", "-.")
#: time budgets (seconds) of the equal-time table when the run's configuration names none
DEFAULT_BUDGETS = (0.5, 1.0, 2.0, 5.0, 10.0, 20.0)


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", str(text)).strip("_") or "x"


def aggregate(rows) -> list[dict]:
    """One entry per configuration: means (and std) over its repeats."""
    out = []
    for group in group_rows(rows).values():
        r0 = group[0]
        t = mean_std(r["seconds"]["total"] for r in group)
        t = (median(r["seconds"]["total"] for r in group), t[1], t[2])  # median: robust to a stalled repeat
        e = mean_std(r["error"]["relmse"] for r in group)
        out.append(
            dict(
                kind=r0["kind"],
                scene=r0["scene"]["name"],
                device=r0["device"]["spec"],
                device_name=r0["device"]["name"],
                method=r0["method"],
                spp=r0["params"]["spp"],
                elements=r0["params"].get("elements"),
                size=f"{r0['params']['width']}x{r0['params']['height']}",
                shadow_rays=r0["params"].get("shadow_rays"),
                n=len(group),
                time=t[0],
                time_std=t[1],
                relmse=e[0],
                relmse_std=e[1],
                mare=mean_std(r["error"]["mare"] for r in group)[0],
                flip=mean_std(r["error"].get("flip") for r in group)[0],
                floor=mean_std(r["error"].get("reference_floor") for r in group)[0],
                solve=median(
                    r["seconds"]["meshing"] + r["seconds"]["form_factors"] + r["seconds"]["solve"]
                    for r in group
                ),
                render=median(r["seconds"]["render"] for r in group),
                build=mean_std(r["seconds"]["build"] for r in group)[0],
                rays_per_s=mean_std(r["rays_per_s"] for r in group)[0],
                memory=max((r["memory"]["device_bytes_peak"] or 0 for r in group), default=0) or None,
                elements_actual=r0.get("elements_actual"),
            )
        )
    order = {m: i for i, m in enumerate((*_methods.names(), *PEER_METHODS))}
    out.sort(
        key=lambda a: (
            a["scene"],
            a["device"],
            _order(order, a["method"]),
            a["method"],
            a["elements"] or 0,
            a["spp"],
        )
    )
    return out


def _order(order, method) -> float:
    """A method's place; its denoised rows right after it."""
    return order.get(method.removesuffix(DENOISE_SUFFIX), 99) + 0.5 * method.endswith(DENOISE_SUFFIX)


def median(values):
    vals = sorted(float(v) for v in values if v is not None)
    if not vals:
        return None
    mid = len(vals) // 2
    return vals[mid] if len(vals) % 2 else 0.5 * (vals[mid - 1] + vals[mid])


def pareto(entries) -> list[dict]:
    """Entries that no other entry beats on both time and error (sorted by time)."""
    pts = sorted(
        (a for a in entries if a["relmse"] is not None and a["time"] is not None),
        key=lambda a: (a["time"], a["relmse"]),
    )
    front, best = [], float("inf")
    for a in pts:
        if a["relmse"] < best:
            front.append(a)
            best = a["relmse"]
    return front


def peer_error_at(peer, t) -> tuple[float | None, bool]:
    """The peer's relMSE at *t* seconds, interpolated linearly in log time and log error between
    the two points of its error-vs-time curve around *t*; outside the curve, extrapolated from its
    end point with slope -1 (relMSE proportional to 1/time: an unbiased estimator whose time grows
    with its samples). Returns (error, extrapolated); (None, False) without a curve."""
    import math

    pts = sorted((a["time"], a["relmse"]) for a in peer if a.get("time") and a.get("relmse"))
    if not pts or not t or t <= 0:
        return None, False
    if t < pts[0][0] or t > pts[-1][0]:
        t0, e0 = pts[0] if t < pts[0][0] else pts[-1]
        return e0 * t0 / t, True
    for (t0, e0), (t1, e1) in zip(pts, pts[1:]):
        if t0 <= t <= t1:
            if t1 == t0:
                return min(e0, e1), False
            f = (math.log(t) - math.log(t0)) / (math.log(t1) - math.log(t0))
            return math.exp(math.log(e0) + f * (math.log(e1) - math.log(e0))), False
    return pts[0][1], False  # t equals the only point's time


def equal_time(ents, peer, budgets) -> list[dict]:
    """Per budget T and engine method: the method's most accurate configuration of the bench grid
    that ran within T (all its element counts and spp levels), the peer's error at that
    configuration's own time (:func:`peer_error_at`) and the ratio peer / ours (> 1: ours has the
    lower error at equal time). Sorted by budget, then by ratio, best first."""
    out = []
    for T in budgets:
        best = {}
        for a in ents:
            if a["relmse"] is None or a["time"] is None or a["time"] > T:
                continue
            if a["method"] not in best or a["relmse"] < best[a["method"]]["relmse"]:
                best[a["method"]] = a
        rows = []
        for method, a in best.items():
            pe, extra = peer_error_at(peer, a["time"])
            ratio = pe / a["relmse"] if pe is not None and a["relmse"] > 0 else None
            rows.append(
                dict(budget=float(T), method=method, entry=a, peer_relmse=pe, extrapolated=extra, ratio=ratio)
            )
        rows.sort(key=lambda r: -(r["ratio"] or 0.0))
        out += rows
    return out


def budgets_of(doc) -> list[float]:
    return [float(b) for b in ((doc.get("config") or {}).get("budgets") or DEFAULT_BUDGETS)]


def _label(a) -> str:
    s = a["method"]
    if a["elements"] is not None:
        s += f" (E={a['elements']})"
    return s


def _fmt(v, spec=".3g", none="–"):
    return none if v is None else format(v, spec)


def _sections(entries):
    """(scene, device spec, device name) -> engine entries, plus the scene's Mitsuba entries."""
    peers = {}
    for a in entries:
        if a["kind"] == "mitsuba":
            peers.setdefault(a["scene"], []).append(a)
    sections = {}
    for a in entries:
        if a["kind"] != "mitsuba":
            sections.setdefault((a["scene"], a["device"], a["device_name"]), []).append(a)
    if not sections:  # only the peer ran: still report it
        for scene, ps in peers.items():
            sections[(scene, "mitsuba:scalar_rgb", ps[0]["device_name"])] = []
    return sections, peers


def _save_loglog(plt, fig, ax, xlabel, ylabel, title, path) -> Path:
    """Log-log axes, labels, grid and legend of a benchmark plot; saved to *path* and closed."""
    from matplotlib.ticker import NullFormatter

    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_plots(doc: dict, outdir) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    entries = aggregate(doc["rows"])
    sections, peers = _sections(entries)
    files = []
    for (scene, spec, dev_name), ents in sections.items():
        fig, ax = plt.subplots(figsize=(7, 5))
        curves = {}
        for a in ents + peers.get(scene, []):
            curves.setdefault((a["method"], a["elements"]), []).append(a)
        elem_order = sorted({a["elements"] for a in ents if a["elements"] is not None})
        for (method, elements), pts in sorted(curves.items(), key=lambda kv: (kv[0][0], kv[0][1] or 0)):
            pts = [p for p in sorted(pts, key=lambda p: p["spp"]) if p["relmse"] and p["time"]]
            if not pts:
                continue
            style = (
                _LINESTYLES[elem_order.index(elements) % len(_LINESTYLES)] if elements is not None else "-"
            )
            if method.endswith(DENOISE_SUFFIX):
                style = "--"
            ax.plot(
                [p["time"] for p in pts],
                [p["relmse"] for p in pts],
                style,
                marker="o",
                ms=4,
                color=METHOD_COLORS.get(method),
                label=_label(pts[0]) + (" [peer]" if method == "mitsuba-path" else ""),
            )
            for p in (pts[0], pts[-1]):
                ax.annotate(
                    f"{p['spp']}",
                    (p["time"], p["relmse"]),
                    fontsize=6,
                    xytext=(2, 2),
                    textcoords="offset points",
                )
        floors = [a["floor"] for a in ents if a["floor"]]
        errs = [a["relmse"] for a in ents + peers.get(scene, []) if a["relmse"]]
        if floors and errs and min(floors) > min(errs) / 100:  # only where it is in the plotted range
            ax.axhline(min(floors), color="0.6", lw=0.8, ls=":", label="reference noise floor")
        files.append(
            _save_loglog(
                plt,
                fig,
                ax,
                "wall time per image, seconds (solve + render; builds excluded)",
                "relMSE against reference",
                f"{scene} on {dev_name}\n(labels: spp)",
                outdir / f"error_vs_time_{slug(scene)}_{slug(spec)}.png",
            )
        )

        eq = equal_time(ents, peers.get(scene, []), budgets_of(doc))
        if any(r["ratio"] for r in eq):
            fig, ax = plt.subplots(figsize=(6, 4.5))
            for method in dict.fromkeys(r["method"] for r in eq):
                pts = [r for r in eq if r["method"] == method and r["ratio"]]
                ax.plot(
                    [r["budget"] for r in pts],
                    [r["ratio"] for r in pts],
                    "-o",
                    ms=4,
                    color=METHOD_COLORS.get(method),
                    label=method,
                )
                for r in pts:  # hollow markers: the peer's error extrapolated past its curve
                    if r["extrapolated"]:
                        ax.plot([r["budget"]], [r["ratio"]], "o", ms=7, mfc="none", color="0.3")
            ax.axhline(1.0, color="black", lw=0.8, ls=":", label="Mitsuba 3 (equal error)")
            files.append(
                _save_loglog(
                    plt,
                    fig,
                    ax,
                    "time budget, seconds (each method's best grid setting within it)",
                    "Mitsuba relMSE / ours at equal time",
                    f"{scene} on {dev_name}\nequal-time error ratio (circled: peer extrapolated)",
                    outdir / f"equal_time_{slug(scene)}_{slug(spec)}.png",
                )
            )

        rad = [a for a in ents if a["elements"] is not None and a["relmse"]]
        if len({a["elements"] for a in rad}) >= 2:
            fig, ax = plt.subplots(figsize=(6, 4.5))
            top_spp = max(a["spp"] for a in rad)
            by_method = {}
            for a in rad:
                if a["spp"] == top_spp:
                    by_method.setdefault(a["method"], []).append(a)
            for method, pts in sorted(by_method.items()):
                pts.sort(key=lambda p: p["elements"])
                ax.plot(
                    [p["elements_actual"] or p["elements"] for p in pts],
                    [p["relmse"] for p in pts],
                    "-o",
                    color=METHOD_COLORS.get(method),
                    label=method,
                )
            files.append(
                _save_loglog(
                    plt,
                    fig,
                    ax,
                    "radiosity elements",
                    f"relMSE at {top_spp} spp",
                    f"{scene} on {dev_name}: error against element count",
                    outdir / f"error_vs_elements_{slug(scene)}_{slug(spec)}.png",
                )
            )
    return files


def summary_markdown(doc: dict, plots=(), plot_dir_rel: str = "") -> str:
    entries = aggregate(doc["rows"])
    sections, peers = _sections(entries)
    m = doc.get("machine", {})
    cfg = doc.get("config", {})
    lines = [
        f"# radiosity-cl bench: {doc.get('created', '')}",
        "",
        f"Machine: {m.get('cpu') or m.get('processor', '?')}, {m.get('cpu_count', '?')} cores, "
        f"{m.get('system', '')}; Python {m.get('python', '')}; radiosity-cl {doc.get('project_version', '')}"
        + (
            f"; load average {m['loadavg_start'][0]:.2f} at the start, {m['loadavg_end'][0]:.2f} at the end "
            f"(1-minute; other work on the machine inflates times)"
            if m.get("loadavg_start") and m.get("loadavg_end")
            else ""
        )
        + ".",
        "",
    ]
    src = doc.get("source") or {}
    if src.get("commit"):
        lines += [
            f"Source: commit `{src['commit'][:12]}`"
            + (
                f" plus uncommitted changes to {len(src['modified_files'])} tracked file(s) "
                f"({', '.join(src['modified_files'][:6])}{', …' if len(src['modified_files']) > 6 else ''})"
                if src.get("dirty")
                else ""
            )
            + ".",
            "",
        ]
    devices = {}
    for r in doc["rows"]:
        devices.setdefault(r["device"]["spec"], r["device"])
    lines += [
        "| device config | name | platform | driver | compute units | sub-devices |",
        "|---|---|---|---|---|---|",
    ]
    for spec, d in devices.items():
        lines.append(
            f"| `{spec}` | {d['name']} | {d['platform']} | {d['driver']} | {d.get('compute_units')} | "
            f"{d.get('sub_devices')} |"
        )
    overrides = "".join(f" ({m}: {v})" for m, v in (cfg.get("method_spp") or {}).items())
    el_overrides = "".join(f" ({m}: {v})" for m, v in (cfg.get("method_elements") or {}).items())
    seed0, reps = cfg.get("seed") or 0, cfg.get("repeat") or 1
    sizes = "".join(
        f" ({Path(k).parent.name if Path(k).stem == 'scene' else Path(k).stem}: {v[0]}x{v[1]})"
        for k, v in (cfg.get("sizes") or {}).items()
    )
    lines += [
        "",
        f"Settings: {cfg.get('width')}x{cfg.get('height')} pixels{sizes}, spp {cfg.get('spp')}{overrides}, "
        f"elements {cfg.get('elements')}{el_overrides}, shadow rays {cfg.get('shadow_rays')}, "
        f"rays/element {cfg.get('rays_per_element') or 'engine default'}, solver {cfg.get('solver')}"
        + (f" ({cfg['iterations']} sweeps)" if cfg.get("iterations") else "")
        + ", "
        f"repeats {reps} (seeds {seed0}..{seed0 + reps - 1}), "
        f"Mitsuba spp {cfg.get('mitsuba_spp')}.",
        "",
        "Times are medians over repeats. Time = wall seconds of the timed solve + render calls, "
        "queues finished (the solve is charged to every "
        "image that uses it; kernel builds are measured apart in a warm-up and excluded). relMSE = "
        "mean((x−r)²/(r²+0.01)), MARE = mean(|x−r|/(|r|+0.01)), per channel, against the reference "
        "named below; "
        "± is the standard deviation over repeats. Memory = peak live bytes of OpenCL buffers "
        "allocated by the "
        "row's own solve and render (pyopencl.Buffer accounting; max(solve peak, what the solution "
        "keeps + render "
        "peak)) unless the engine reports its own.",
        "",
    ]
    refs = {}
    for r in doc["rows"]:
        refs.setdefault(r["scene"]["name"], r["reference"])
    for scene, ref in refs.items():
        lines.append(
            f"Reference for {scene}: {ref['source']}"
            + (f", {ref['spp']} spp" if ref.get("spp") else "")
            + (f" (`{Path(ref['path']).name}`)" if ref.get("path") else "")
        )
    lines.append("")
    head = (
        "| method | elements | spp | time s | solve s | render s | relMSE | MARE | FLIP | Mrays/s "
        "| peak MiB |\n"
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    )
    plot_names = {Path(p).name for p in plots}
    for (scene, spec, dev_name), ents in sections.items():
        sizes = sorted({a["size"] for a in ents + peers.get(scene, [])})
        lines += [f"## {scene} on `{spec}` ({dev_name})", "", f"Image size {', '.join(sizes)}.", "", head]
        for a in ents + sorted(peers.get(scene, []), key=lambda a: a["spp"]):
            t = _fmt(a["time"], ".4f") + (f" ± {a['time_std']:.4f}" if a["n"] > 1 else "")
            e = _fmt(a["relmse"], ".4g") + (
                f" ± {a['relmse_std']:.2g}" if a["n"] > 1 and a["relmse"] is not None else ""
            )
            lines.append(
                f"| {a['method']}{' (peer)' if a['kind'] == 'mitsuba' else ''} | "
                f"{_fmt(a['elements'], 'd')} | {a['spp']} | {t} | "
                f"{_fmt(a['solve'] if a['elements'] is not None else None, '.4f')} | "
                f"{_fmt(a['render'], '.4f')} | {e} | "
                f"{_fmt(a['mare'], '.4g')} | {_fmt(a['flip'], '.4f')} | "
                f"{_fmt(a['rays_per_s'] / 1e6 if a['rays_per_s'] else None, '.2f')} | "
                f"{_fmt(a['memory'] / 2**20 if a['memory'] else None, '.2f')} |"
            )
        front = pareto(ents + peers.get(scene, []))
        if front:
            lines += [
                "",
                "Least error for the time you have (Pareto front: each line is the most accurate "
                "configuration that runs within that time):",
                "",
                "| time ≤ s | method | elements | spp | relMSE |",
                "|---:|---|---:|---:|---:|",
            ]
            for a in front:
                lines.append(
                    f"| {a['time']:.4f} | {a['method']} | {_fmt(a['elements'], 'd')} | {a['spp']} | "
                    f"{a['relmse']:.4g} |"
                )
        eq = equal_time(ents, peers.get(scene, []), budgets_of(doc))
        if peers.get(scene) and eq:
            lines += [
                "",
                "Equal time against Mitsuba 3: for each time budget, each method's most accurate "
                "setting of the grid within it, and Mitsuba's relMSE at that setting's own time "
                "(log-log interpolation on its error-vs-time curve; * extrapolated past the curve "
                "with relMSE ∝ 1/time). Ratio = Mitsuba's relMSE / ours (> 1: ours is better).",
                "",
                "| budget s | method | elements | spp | time s | relMSE | Mitsuba relMSE | ratio |",
                "|---:|---|---:|---:|---:|---:|---:|---:|",
            ]
            for r in eq:
                a = r["entry"]
                lines.append(
                    f"| {r['budget']:g} | {r['method']} | {_fmt(a['elements'], 'd')} | {a['spp']} | "
                    f"{a['time']:.4f} | {a['relmse']:.4g} | {_fmt(r['peer_relmse'], '.4g')}"
                    f"{'*' if r['extrapolated'] else ''} | {_fmt(r['ratio'], '.3g')} |"
                )
        builds = {a["method"]: a["build"] for a in ents if a["build"]}
        if builds:
            lines += [
                "",
                "Kernel builds in the warm-up (cold, s): "
                + ", ".join(f"{k} {v:.2f}" for k, v in sorted(builds.items())),
            ]
        for kind in ("error_vs_time", "equal_time", "error_vs_elements"):
            name = f"{kind}_{slug(scene)}_{slug(spec)}.png"
            if name in plot_names:
                lines += ["", f"![{kind.replace('_', ' ')}: {scene} on {spec}]({plot_dir_rel}{name})"]
        lines.append("")
    if doc.get("failures"):
        lines += [
            "## Failures",
            "",
            "| scene | device | what | method | spp | elements | error |",
            "|---|---|---|---|---|---|---|",
        ]
        for f in doc["failures"]:
            lines.append(
                f"| {f['scene']} | `{f['device']}` | {f['what']} | {f.get('method') or ''} | "
                f"{_fmt(f.get('spp'), 'd')} | {_fmt(f.get('elements'), 'd')} | "
                f"{str(f['error']).replace('|', '/')[:200]} |"
            )
        lines.append("")
    if doc.get("partial"):
        lines += ["**This run was interrupted: the tables hold the rows measured before that.**", ""]
    from .device_figures import markdown as figures_markdown

    lines += figures_markdown(doc.get("device_figures") or {})
    return "\n".join(lines).rstrip() + "\n"


def write_report(doc: dict, outdir, plots_subdir: str = "plots") -> tuple[Path, list[Path]]:
    """Write ``summary.md`` and the PNG plots under *outdir*; return their paths."""
    from ..output import atomic_path

    outdir = Path(outdir)
    plots = write_plots(doc, outdir / plots_subdir)
    md = summary_markdown(doc, plots, plot_dir_rel=f"{plots_subdir}/")
    path = outdir / "summary.md"
    with atomic_path(path) as tmp:
        tmp.write_text(md)
    return path, plots
