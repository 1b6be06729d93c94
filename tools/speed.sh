#!/usr/bin/env bash
# Time per fluid-particle-step (us) of the step, median of three runs, one thread by default.
# Usage: tools/speed.sh [BINARY]   (default target/release/imps; THREADS=2 for two threads;
#        ONLY=bench for the MPS-Basic dam breaks of cases/bench/ alone)
# Rows: case, particles, median us/particle-step over three runs of 1000 steps (sphere 200).
set -euo pipefail
bin=${1:-target/release/imps}
threads=${THREADS:-1}
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
run() { # label, steps, case, extra args
  local label=$1 steps=$2 case_file=$3; shift 3
  local times=()
  for _ in 1 2 3; do
    RAYON_NUM_THREADS=$threads "$bin" run "$case_file" --steps "$steps" --out "$out" "$@" >/dev/null 2>&1
    times+=("$(python3 -c "import json; s=json.load(open('$out/summary.json')); print(s['particles'], s['us_per_particle_step'])")")
  done
  printf '%s\n' "${times[@]}" | python3 -c "
import sys, statistics
rows = [l.split() for l in sys.stdin]
print('%-34s %6s %8.3f' % ('$label', rows[0][0], statistics.median(float(r[1]) for r in rows)))"
}
echo "threads: $threads"
bench() { # MPS-Basic's 2D dam break (cases/bench/), imps's physics and MPS-Basic's
  for l in 025 0125 005; do
    local c=cases/bench/dam_break_mps_basic_l$l.toml
    run "MPS-Basic dam break l$l" 500 "$c"
    run "  c_s 1490.7, gamma 0.2" 500 "$c" --set numerics.sound_speed=1490.7 \
      --set numerics.ppe.source_relaxation=0.2
    run "  c_s 1490.7, gamma 0.2, deflated" 500 "$c" --set numerics.sound_speed=1490.7 \
      --set numerics.ppe.source_relaxation=0.2 --set numerics.ppe.preconditioner=deflated
  done
}
if [ "${ONLY:-}" = bench ]; then
  bench
  exit 0
fi
run "dam_break_2d, l = 13.5 mm" 1000 cases/dam_break_2d.toml --set numerics.spacing=0.0135
run "dam_break_2d (l = 3.65 mm)" 1000 cases/dam_break_2d.toml
run "dam_break_2d, l = 2.9 mm" 1000 cases/dam_break_2d.toml --set numerics.spacing=0.0029
run "hydrostatic_circle (paper case)" 1000 cases/hydrostatic_circle.toml
run "hydrostatic_sphere (3D)" 200 cases/hydrostatic_sphere.toml
bench
