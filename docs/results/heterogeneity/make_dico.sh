#!/usr/bin/env bash
# The dico worked example of docs/heterogeneity.md: a sweep over SND targets on het_mass, then
# the SND of each trained team measured by `hetmarl snd` (outputs: dico_*.txt beside this file).
set -euo pipefail
cd "$(dirname "$0")/../../.."
OUT=docs/results/heterogeneity
{ echo "\$ hetmarl sweep $OUT/dico_targets.yaml --workers 1 --out runs/sweeps/dico_targets"
  hetmarl sweep "$OUT/dico_targets.yaml" --workers 1 --out runs/sweeps/dico_targets; } > "$OUT/dico_sweep.txt" 2>&1
for target in 0.0 0.5 1.0; do
    dir="runs/sweeps/dico_targets/snd_target=$target,seed=0"
    { echo "\$ hetmarl snd $dir --episodes 4 --out $OUT/dico_snd_$target.png"; hetmarl snd "$dir" --episodes 4 --out "$OUT/dico_snd_$target.png"; } > "$OUT/dico_snd_$target.txt" 2>&1
done
