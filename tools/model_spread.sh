#!/usr/bin/env bash
# Near-wall hydrostatic error of both wall models over several initial lattices (the
# result of one run is sensitive to small perturbations: compare spreads, not single runs).
# Usage: tools/model_spread.sh CASE [--set KEY=VALUE]... [--average-last K]
# OFFSETS="0.1, 0.5;0.9, 0.5;0.5, 0.1;0.5, 0.7" picks other lattice offsets (2D; a third
# component 0.5 is added in 3D); the default is "0.5, 0.5;0.3, 0.5;0.7, 0.5;0.5, 0.3".
# Columns: model, lattice offset, near-wall RMS (averaged, instantaneous), bias, close
# pairs, RMS within 2 re of the wall's lowest point, mean C there (fractions of rho g H).
set -euo pipefail
case_file=$1; shift
bin=${IMPS:-target/release/imps}
for model in flat corrected; do
  IFS=';' read -ra offsets <<< "${OFFSETS:-0.5, 0.5;0.3, 0.5;0.7, 0.5;0.5, 0.3}"
  for off in "${offsets[@]}"; do
    dim=$(grep -E '^dimension' "$case_file" | grep -oE '[23]')
    [ "$dim" = 3 ] && off="$off, 0.5"
    if out=$("$bin" hydrostatic "$case_file" --set wall.model=$model --set "fluid.lattice_offset=[$off]" "$@" 2>/dev/null); then
      echo "$out" | python3 -c "import json,sys; r=json.load(sys.stdin); x=r['hydrostatic']; print('$model', '[$off]', '%.4f %.4f %.4f %d %.4f %.3f' % (x['rms_averaged'], x['rms_instantaneous'], x['bias_averaged'], x['close_count'], x['rms_bottom'], x['correction_bottom']))"
    else
      echo "$model [$off] failed (diverged or bad input)"
    fi
  done
done
