#!/usr/bin/env bash
# The samplers compared on the transformer study (docs/tuning.md), in one command:
# renders 8,000 160-px Tango crops and 500 test images, runs `satpose tune transformer`
# with GP-UCB, random search and TPE for each seed (30 trials each, JOBS studies at a
# time, one core each), checks that the trial budget ranks like a 4x longer one, retrains
# the baseline and GP-UCB's stable optimum (seed 0) at 1,500 steps, evaluates both on the
# test images and prints the comparison (written to WORK/compare).
#   bash scripts/tune_transformer_study.sh [WORK]     # everything, in WORK (runs/tune-transformer)
#   SEEDS="0" JOBS=1 bash scripts/tune_transformer_study.sh   # one seed, one process
# Rerun to resume: renders and finished studies are kept, a study resumes its trials.
# 6 x 30 trials of about a minute of one core each (42 to 64 s on average per study),
# then about 33 minutes of checks: under 2 hours on 2 cores (measured: 2 minutes of
# rendering, then 104 from the first trial to the comparison).
set -euo pipefail
cd "$(dirname "$0")/.."
work=${1:-runs/tune-transformer}
jobs=${JOBS:-2}
seeds=${SEEDS:-0 1}
trials=${TRIALS:-30}
py=${PYTHON:-.venv/bin/python}
sp=("$py" -m satpose)
mkdir -p "$work/studies"

[ -f "$work/crops/.done" ] || {
  "${sp[@]}" render "$work/crops" --crops 8000 --crop-size 160 --seed 31 --no-progress
  touch "$work/crops/.done"
}
[ -f "$work/test/.done" ] || {
  "${sp[@]}" render "$work/test" --test 500 --size 960x600 --seed 9001 --no-progress
  touch "$work/test/.done"
}

study() {  # study SAMPLER SEED: one study, its log beside its folder
  local name="$1-s$2"
  "${sp[@]}" tune transformer --data "$work/crops" --study "$name" --sampler "$1" --seed "$2" \
    --trials "$trials" --out "$work/studies/$name" --no-progress > "$work/studies/$name.log" 2>&1
  echo "$name: $(tail -n 1 "$work/studies/$name.log")"
}
for seed in $seeds; do
  for sampler in gp-ucb random tpe; do
    while [ "$(jobs -rp | wc -l)" -ge "$jobs" ]; do sleep 5; done
    study "$sampler" "$seed" &
  done
done
wait

"$py" bench/bench_tune_budget.py --data "$work/crops" --out "$work/budget" --points 5
"$py" bench/bench_tune_optimum.py --study "$work/studies/gp-ucb-s${seeds%% *}" \
  --data "$work/crops" --test "$work/test" --out "$work/optimum" --steps 1500
"$py" bench/bench_tune_study.py --studies "$work/studies" --out "$work/compare" \
  --budget "$work/budget/budget.json" --optimum "$work/optimum"
