#!/bin/bash
# issue 17, quiet: reichert at a17ec88 against today's main (5b88b54) and two-pass, Cornell box 64x64, 1024 elements
common="--spp 4,16 --elements 1024 --rays-per-element auto --mitsuba-spp 16 --reference-spp 4096 --no-plots --devices cpu"
uptime
(cd /work/wt/baseline && PYTHONPATH=/work/wt/baseline python -m radiosity_cl.cli bench /work/main/scenes/cornell_box/scene.xml@64x64 --methods reichert $common -o /work/wt/runs/i14/r6_old) > /work/wt/runs/i14/r6_old.log 2>&1
uptime
(cd /work/main && PYTHONPATH=/work/main python -m radiosity_cl.cli bench /work/main/scenes/cornell_box/scene.xml@64x64 --methods two-pass,reichert --spp 4,16,64 --method-spp reichert=4,16,64 --elements 1024 --rays-per-element auto --mitsuba-spp 16 --reference-spp 4096 --no-plots --devices cpu --denoise none -o /work/wt/runs/i14/r6_new) > /work/wt/runs/i14/r6_new.log 2>&1
uptime
