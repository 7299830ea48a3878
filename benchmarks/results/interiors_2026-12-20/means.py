"""Image means of two-pass / rushmeier / reichert against a converged path (max_depth -1) on a scene.
usage: python means.py SCENE W H PATH_SPP PATH_SEEDS SPP [target_error]"""
import json, sys, time
import numpy as np
import radiosity_cl
from radiosity_cl import Context
from radiosity_cl.color import luminance
from radiosity_cl.radiosity import api as rapi
from radiosity_cl.render.api import render

name, W, H, pspp, pseeds, spp = sys.argv[1], *map(int, sys.argv[2:7])
target = float(sys.argv[7]) if len(sys.argv) > 7 else 0.05
scene = radiosity_cl.load_file(f"/work/main/scenes/{name}/scene.xml")
ctx = Context()
out = {"scene": name, "W": W, "H": H, "target_error": target}
t = time.perf_counter()
m = [float(luminance(render(ctx, scene, method="path", spp=pspp, width=W, height=H, max_depth=-1, seed=100 + s)[0]).mean()) for s in range(pseeds)]
ref, se_ref = float(np.mean(m)), float(np.std(m, ddof=1) / np.sqrt(len(m)))
out["path"] = dict(mean=ref, se=se_ref, seconds=time.perf_counter() - t, spp=pspp, seeds=pseeds)
print(f"path {ref:.5f} +- {se_ref:.5f} ({time.perf_counter()-t:.1f} s)", flush=True)
t = time.perf_counter()
sol = rapi.solve(ctx, scene, seed=0, target_error=target)
print(f"solve {time.perf_counter()-t:.1f} s, {sol.stats['n_elements']} el, est {sol.stats['rel_error_indirect']:.3f}", flush=True)
for method in ("two-pass", "rushmeier", "reichert"):
    t = time.perf_counter()
    mm = [float(luminance(render(ctx, scene, method=method, spp=spp, width=W, height=H, max_depth=-1, seed=s, solution=sol)[0]).mean()) for s in range(1, 1 + int(__import__("os").environ.get("NSEEDS", "2")))]
    got, se = float(np.mean(mm)), float(np.std(mm, ddof=1) / np.sqrt(len(mm)))
    out[method] = dict(mean=got, se=se, rel=got / ref - 1, seconds=time.perf_counter() - t)
    print(f"{method:10s} {got:.5f} +- {se:.5f}  {got/ref-1:+.2%}  ({time.perf_counter()-t:.1f} s)", flush=True)
json.dump(out, open(f"means_{name}_{W}x{H}.json", "w"), indent=1)
