#!/usr/bin/env bash
# Benchmark: one communication step of the paper's case (cases/hydrostatic_circle.toml,
# 2420 particles, corrected model) as an FMU doStep of one dt, driven by FMPy, against
# `imps run`'s step, both on one thread pinned to one core, in interleaved rounds; prints
# each round and the median ratio. Needs `tools/test.sh --setup` (FMPy) and the release
# builds of imps and imps-fmu.  Usage: tools/fmu_cost.sh [ROUNDS] [STEPS]
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=${1:-5}
steps=${2:-300}
python=$(tools/test.sh --setup)
tmp=$(mktemp -d)
target/release/imps fmu cases/hydrostatic_circle.toml -o "$tmp/paper.fmu" >/dev/null
ratios=()
for _ in $(seq "$rounds"); do
  RAYON_NUM_THREADS=1 taskset -c 1 target/release/imps run cases/hydrostatic_circle.toml \
    --steps "$steps" --quiet --out "$tmp/run" >/dev/null
  run=$("$python" -c "import json; s = json.load(open('$tmp/run/summary.json')); print(s['wall_seconds'] / s['steps'])")
  fmu=$(taskset -c 1 "$python" tools/check_fmu.py cost "$tmp/paper.fmu" "$steps" 1 |
    "$python" -c "import json, sys; print(json.load(sys.stdin)['mean_do_step_seconds'])")
  ratio=$("$python" -c "print($fmu / $run)")
  ratios+=("$ratio")
  echo "imps run ${run} s/step, FMU doStep ${fmu} s, ratio ${ratio}"
done
"$python" -c "import statistics, sys; print('median ratio', statistics.median(map(float, sys.argv[1:])))" "${ratios[@]}"
rm -rf "$tmp"
