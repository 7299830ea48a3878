#!/bin/bash
# issue 17: reichert today (462a250) against a17ec88 at equal settings, interleaved old/new/old/new
common="--methods reichert --spp 4,16 --elements 1024 --rays-per-element auto --mitsuba-spp 16 --reference-spp 4096 --no-plots --devices cpu"
for k in 1 2; do
  uptime
  (cd /work/wt/baseline && PYTHONPATH=/work/wt/baseline nice python -m radiosity_cl.cli bench /work/main/scenes/cornell_box/scene.xml@64x64 $common -o /work/wt/runs/i14/r5_old_$k) > /work/wt/runs/i14/r5_old_$k.log 2>&1
  uptime
  (cd /work/wt/m2 && PYTHONPATH=/work/wt/m2 nice python -m radiosity_cl.cli bench /work/main/scenes/cornell_box/scene.xml@64x64 $common --denoise none -o /work/wt/runs/i14/r5_new_$k) > /work/wt/runs/i14/r5_new_$k.log 2>&1
done
uptime
echo done
