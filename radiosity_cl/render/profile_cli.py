"""``radiosity-cl profile SCENE [render options] [--json|--csv]``: render, then print where the time went.

Why: every kernel launch and host phase is recorded by the one launch wrapper; this prints that
table (per kernel: launches, total, mean, min, max, share, Mrays/s) plus program build times
(cold builds versus in-process cache hits), the numbers to look at before optimising.
"""

from __future__ import annotations

import csv
import io
import json
import sys

from .cli import _json_default, add_render_options, do_render, parse_aovs, stats_dict


def add_arguments(p):
    add_render_options(p)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--json", action="store_true", help="print JSON (kernel rows, builds, render info)")
    g.add_argument("--csv", action="store_true", help="print the kernel table as CSV")


def run(args) -> int:
    from ..device.launch import format_table
    from .cli import prepare

    ctx, scene, solution = prepare(args)
    _, layers = do_render(args, ctx, scene, solution, parse_aovs(args.aov))
    info = layers.pop("_info")
    rows = ctx.launcher.table()
    if args.json:
        print(json.dumps(stats_dict(ctx, info, scene, solution), indent=2, default=_json_default))
        return 0
    if args.csv:
        buf = io.StringIO()
        keys = [
            "name",
            "kind",
            "launches",
            "total_ms",
            "mean_ms",
            "min_ms",
            "max_ms",
            "share",
            "rays",
            "rays_per_s",
        ]
        w = csv.DictWriter(buf, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow(r)
        sys.stdout.write(buf.getvalue())
        return 0
    print(
        f"{info.method} {info.width}x{info.height} {info.spp_done} spp, {info.rays} rays, "
        f"{info.seconds:.3f} s "
        f"({info.rays / max(info.seconds, 1e-9) / 1e6:.2f} Mrays/s), elements: {info.n_elements or '-'}"
    )
    print(format_table(rows))
    print()
    from ..device import pool as _pool

    whole = _pool.since(ctx, None)  # the radiosity pass (when solved here) and the render
    for what, figs in (("the whole run", whole), ("the render", info.devices)):
        if figs:  # several devices: what each did (LuxCoreRender's console: rate and share per device)
            print(f"devices, {what}")
            print(_pool.format_figures(figs))
            print()
    print(f"{'program build':<34} {'seconds':>9} {'cached':>7}")
    for r in ctx.programs.records:
        print(f"{r.file:<34} {r.seconds:>9.3f} {'yes' if r.cached else 'cold':>7}")
    return 0
