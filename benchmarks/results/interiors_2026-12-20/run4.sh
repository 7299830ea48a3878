#!/bin/bash
# issue 17/14: reichert (with its secondary ray and split clusters, 462a250) against two-pass in one run
set -x
common="--spp 1,4,16,64 --method-spp reichert=1,4,16 --elements 256,1024 --rays-per-element auto --mitsuba-spp 4,16,64 --no-plots --devices cpu --denoise none"
for sc in cornell_box@64x64 office@64x48 bathroom@64x64; do
  n=${sc%@*}
  if [ $n = cornell_box ]; then r="--reference-spp 4096"; else r="--reference-spp 1024"; fi
  uptime
  (cd /work/wt/m2 && PYTHONPATH=/work/wt/m2 nice python -m radiosity_cl.cli bench /work/main/scenes/$n/scene.xml@${sc#*@} --methods two-pass,reichert $common $r -o /work/wt/runs/i14/r4_$n) > /work/wt/runs/i14/r4_$n.log 2>&1
  uptime
done
echo done
