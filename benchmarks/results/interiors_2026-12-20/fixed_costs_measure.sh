#!/bin/bash
# quiet before/after: old = /work/wt/m1 (main at 1eebbd0), new = /work/main
cd /work/wt/runs/final
run() {  # tag tree args...
  local tag=$1 tree=$2; shift 2
  local t0=$(date +%s.%N)
  PYTHONPATH=$tree python -m radiosity_cl.cli render "$@" --stats $tag.json -o $tag.exr --quiet > $tag.log 2>&1
  local t1=$(date +%s.%N)
  python - "$tag" "$t0" "$t1" <<'PY'
import json,sys
tag,t0,t1=sys.argv[1],float(sys.argv[2]),float(sys.argv[3])
d=json.load(open(tag+'.json'))
ph=d.get('phases',{})
print(f"{tag:28s} cli wall {t1-t0:6.2f} s | stats wall {d.get('wall_seconds',0):6.2f} | " + " ".join(f"{k} {v:.2f}" for k,v in ph.items()) + f" | el {d.get('n_elements')} | {d.get('rays_per_second',0)/1e6:.2f} Mrays/s")
PY
}
echo "# $(date -u +%H:%M) load $(cut -d' ' -f1-3 /proc/loadavg)"
for rep in 1 2; do
 for tree in m1 main; do
  T=/work/wt/m1; [ $tree = main ] && T=/work/main
  run cornell_readme_${tree}_$rep $T /work/main/scenes/cornell_box/scene.xml --spp 16 --width 512 --height 512 --elements 4096 --shadow-rays 4
  run office_${tree}_$rep $T /work/main/scenes/office/scene.xml --width 64 --height 48 --spp 16
  run bathroom_${tree}_$rep $T /work/main/scenes/bathroom/scene.xml --width 64 --height 64 --spp 16
 done
done
echo "# $(date -u +%H:%M) load $(cut -d' ' -f1-3 /proc/loadavg)"
