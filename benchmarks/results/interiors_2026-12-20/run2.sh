#!/bin/bash
# issue 14/17 goals: today's main (default solver: stochastic) against a17ec88 (its default: stored-F Jacobi, pilot)
set -x
cd /work/main
common="--spp 1,4,16,64 --method-spp reichert=1,4 --elements 256,1024 --rays-per-element auto --mitsuba-spp 4,16,64 --no-plots --devices cpu"
for sc in office@64x48 bathroom@64x64 cornell_box@64x64; do
  n=${sc%@*}
  if [ $n = cornell_box ]; then m="--methods two-pass,reichert --method-spp reichert=1,4,16 --reference-spp 4096"; else m="--methods two-pass,rushmeier,reichert --reference-spp 1024"; fi
  uptime
  (cd /work/wt/baseline && PYTHONPATH=/work/wt/baseline nice python -m radiosity_cl.cli bench /work/main/scenes/$n/scene.xml@${sc#*@} $common $m -o /work/wt/runs/i14/old_$n) > /work/wt/runs/i14/old_$n.log 2>&1
  uptime
  (cd /work/wt/m0 && PYTHONPATH=/work/wt/m0 nice python -m radiosity_cl.cli bench /work/main/scenes/$n/scene.xml@${sc#*@} $common $m --solver stochastic --denoise none -o /work/wt/runs/i14/new_$n) > /work/wt/runs/i14/new_$n.log 2>&1
  uptime
done
echo done
