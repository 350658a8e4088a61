#!/usr/bin/env bash
# Remakes the worked examples of docs/heterogeneity.md from the quick reproduction runs
# (`hetmarl reproduce all --scale quick` writes them under reproduce/quick/runs/).
# Each command's output is kept beside its figure, as NAME.txt.
set -euo pipefail
cd "$(dirname "$0")/../../.."
RUNS=reproduce/quick/runs
OUT=docs/results/heterogeneity
run() {  # run NAME COMMAND...: prints the command, then its output, into OUT/NAME.txt
    local name=$1
    shift
    { echo "\$ $*"; "$@"; } > "$OUT/$name.txt" 2>&1
}
for pair in het_mass:het_mass give_way_paper:give_way_paper give_way:give_way \
    joint_passage_size:joint_passage_size "joint_passage:joint_passage-obs_noise"; do
    scenario=${pair%%:*}
    sweep=${pair#*:}
    for model in gppo hetgppo; do
        dir="$RUNS/$sweep/name=$model,seed=0"
        [ "$scenario" = joint_passage ] && dir="$RUNS/$sweep/name=$model,obs_noise=0.0,seed=0"
        [ "$scenario" = joint_passage ] && run "snd_${scenario}_$model" hetmarl snd "$dir" --episodes 4 --out "$OUT/snd_${scenario}_$model.png"
        run "typing_${scenario}_$model" hetmarl typing "$dir" --episodes 4 --out "$OUT/typing_${scenario}_$model.png"
        run "taxonomy_${scenario}_$model" hetmarl taxonomy "$dir" --episodes 4
    done
done
# give_way_paper's HetGPPO episodes end before the default swap step (100): swap inside them.
for model in gppo hetgppo; do
    dir="$RUNS/give_way_paper/name=$model,seed=0"
    run "typing_give_way_paper_${model}_swap30" hetmarl typing "$dir" --episodes 4 --swap-step 30 \
        --out "$OUT/typing_give_way_paper_${model}_swap30.png"
done
