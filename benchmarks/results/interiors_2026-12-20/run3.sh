#!/bin/bash
# issue 14 goal on the office with a wider grid (4096 elements, 256 spp): today's main vs a17ec88
set -x
common="--methods two-pass,rushmeier --spp 16,64,256 --elements 1024,4096 --rays-per-element auto --mitsuba-spp 16,64 --reference-spp 1024 --no-plots --devices cpu"
uptime
(cd /work/wt/baseline && PYTHONPATH=/work/wt/baseline nice python -m radiosity_cl.cli bench /work/main/scenes/office/scene.xml@64x48 $common -o /work/wt/runs/i14/old3_office) > /work/wt/runs/i14/old3_office.log 2>&1
uptime
(cd /work/wt/m0 && PYTHONPATH=/work/wt/m0 nice python -m radiosity_cl.cli bench /work/main/scenes/office/scene.xml@64x48 $common --solver stochastic --denoise none -o /work/wt/runs/i14/new3_office) > /work/wt/runs/i14/new3_office.log 2>&1
uptime
echo done
