#!/usr/bin/env bash
# Side by side with the C++ code MPS-Basic (https://github.com/MPS-Basic/MPS-Basic) on its
# own 2D dam break at l = 0.025, 0.0125 and 0.005 m (dt = 0.04 l, 500 steps), one thread
# each, interleaved rounds: MPS-Basic's time per fluid-particle-step against imps's on the
# matching cases of cases/bench/ with MPS-Basic's physics (c_s 1490.7 m/s, relaxation 0.2;
# the `deflated` and the `auto` preconditioner) and with imps's own (c_s 20 m/s, the cases as
# they are); docs/performance.md, "MPS-Basic side by side".
#
# Usage: tools/mps_basic.sh MPS_BASIC_DIR [IMPS_BINARY] [ROUNDS]
#   MPS_BASIC_DIR  a checkout of MPS-Basic with, in MPS_BASIC_DIR/inc, the headers its
#                  CMake build fetches: argparse/argparse.hpp (p-ranav/argparse) and csv.h
#                  (ben-strasser/fast-cpp-csv-parser); Eigen and yaml-cpp from the system
#                  (Debian: apt install libeigen3-dev libyaml-cpp-dev).
# MPS-Basic is built with g++ -O3 -DNDEBUG -fopenmp and run with OMP_NUM_THREADS=1; its
# time per step is (T(500 steps) - T(50 steps)) / 450, which leaves out its start and its
# output, over its fluid particles (the column's lattice points on the walls' faces
# included: 231, 861, 5151; imps's column has 200, 800, 5000).
set -euo pipefail
src=$(cd "$1" && pwd)
bin=$(realpath "${2:-target/release/imps}")
rounds=${3:-3}
root=$(cd "$(dirname "$0")/.." && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cd "$src"
flags=(-std=c++17 -O3 -DNDEBUG -I/usr/include/eigen3 -Iinc -Isrc)
lib=(src/particle.cpp src/particles.cpp src/particles_exporter.cpp)
g++ "${flags[@]}" -fopenmp $(ls src/*.cpp src/*/*.cpp src/*/*/*.cpp) -lyaml-cpp -o "$work/mps"
declare -A fluid
for l in 025 0125 005; do
  # The generator's spacing, and its output directory, for this size.
  sed -e "s/double l0      = 0.025;/double l0      = 0.$l;/" \
    -e "s|\"input/dambreak\"|\"$work/in$l\"|" generator/generate_dambreak.cpp >"$work/gen$l.cpp"
  g++ "${flags[@]}" -Igenerator "$work/gen$l.cpp" generator/generator_src/generator_dialogue.cpp \
    "${lib[@]}" -o "$work/gen$l"
  "$work/gen$l" >/dev/null
  fluid[$l]=$(awk 'NR > 2 && $1 == 1 { n++ } END { print n }' "$work/in$l/input.prof")
  dt=$(python3 -c "print(round(0.04 * 0.$l, 10))")
  for steps in 500 50; do
    end=$(python3 -c "print(round($steps * $dt, 10))")
    mkdir -p "$work/in$l/s$steps"
    cp "$work/in$l/input.prof" "$work/in$l/s$steps/"
    sed -e "s/^particleDistance: .*/particleDistance: 0.$l/" -e "s/^dt: .*/dt: $dt/" \
      -e "s/^endTime: .*/endTime: $end/" -e "s/^outputPeriod: .*/outputPeriod: $end/" \
      -e "s/^numPhysicalCores: .*/numPhysicalCores: 1/" input/dambreak/settings.yml \
      >"$work/in$l/s$steps/settings.yml"
  done
done
cd "$root"
seconds() { # settings file: MPS-Basic's run time [s]
  local t0 t1
  # (MPS-Basic refuses an output directory that holds a run.)
  rm -rf "$work/out" && mkdir -p "$work/out"
  t0=$(date +%s.%N)
  OMP_NUM_THREADS=1 "$work/mps" --setting "$1" --output "$work/out" >/dev/null 2>&1
  t1=$(date +%s.%N)
  python3 -c "print($t1 - $t0)"
}
imps() { # size, --set values: imps's us per fluid-particle-step
  local l=$1 sets=()
  shift
  for s in "$@"; do sets+=(--set "$s"); done
  RAYON_NUM_THREADS=1 "$bin" run "cases/bench/dam_break_mps_basic_l$l.toml" -q --steps 500 \
    "${sets[@]}" --out "$work/imps" >/dev/null
  python3 -c "import json; print(json.load(open('$work/imps/summary.json'))['us_per_particle_step'])"
}
physics=(numerics.sound_speed=1490.7 numerics.ppe.source_relaxation=0.2)
echo "# us per fluid-particle-step and imps / MPS-Basic: imps with MPS-Basic's physics"
echo "# (deflated; auto), with its own (the case as it is)"
echo "size round MPS-Basic deflated ratio auto ratio own ratio"
for r in $(seq "$rounds"); do
  for l in 025 0125 005; do
    long=$(seconds "$work/in$l/s500/settings.yml")
    short=$(seconds "$work/in$l/s50/settings.yml")
    d=$(imps "$l" "${physics[@]}" numerics.ppe.preconditioner=deflated)
    a=$(imps "$l" "${physics[@]}" numerics.ppe.preconditioner=auto)
    o=$(imps "$l")
    python3 -c "
m = ($long - $short) / 450 / ${fluid[$l]} * 1e6
print('l0.$l $r %.2f %.3f %.3f %.3f %.3f %.3f %.3f' % (m, $d, $d / m, $a, $a / m, $o, $o / m))"
  done
done
