"""Equal-time relMSE, today's main against a17ec88, from the two bench.json of each scene."""
import json, sys
from pathlib import Path
D = Path("/work/wt/runs/i14")
BUDGETS = [1, 2, 5, 10, 20, 40]
def rows(p):
    d = json.load(open(p))
    return [r for r in d["rows"] if r["kind"] == "engine" and r["error"]["relmse"] is not None]
def best(rs, m, t):
    c = [r for r in rs if r["method"] == m and r["seconds"]["total"] <= t]
    if not c: return None
    r = min(c, key=lambda r: r["error"]["relmse"])
    return r
for sc in ("office", "bathroom"):
    po, pn = D / f"old_{sc}/bench.json", D / f"new_{sc}/bench.json"
    if not (po.is_file() and pn.is_file()): print(sc, "missing"); continue
    ro, rn = rows(po), rows(pn)
    print(f"## {sc}")
    print("| method | budget s | a17ec88 best relMSE (setting, s) | today best relMSE (setting, s) | ratio |")
    print("|---|---:|---|---|---:|")
    for m in ("two-pass", "rushmeier", "reichert"):
        for t in BUDGETS:
            a, b = best(ro, m, t), best(rn, m, t)
            f = lambda r: "—" if r is None else f"{r['error']['relmse']:.4g} ({r['params']['elements']} el, {r['params']['spp']} spp, {r['seconds']['total']:.2f} s)"
            ratio = "—" if a is None or b is None else f"{a['error']['relmse']/b['error']['relmse']:.2f}x"
            print(f"| {m} | {t} | {f(a)} | {f(b)} | {ratio} |")
    for lab, rs in (("a17ec88", ro), ("today", rn)):
        print(lab, "all rows:", " ; ".join(f"{r['method']} {r['params']['elements']}/{r['params']['spp']}: {r['error']['relmse']:.4g} {r['seconds']['total']:.2f}s" for r in rs))
