#!/usr/bin/env bash
# The studies of docs/accuracy-vs-time.md and the report (docs/study.md). Each study
# resumes: a study directory that holds results keeps them, and only missing runs run
# (delete a directory to rerun it). Usage: tools/accuracy_study.sh [JOBS] (default 2).
# About 20 minutes on a 2-core machine with JOBS=2 (19.5 minutes for docs/accuracy-vs-time.md).
set -euo pipefail
jobs=${1:-2}
bin=${IMPS:-target/release/imps}
data=docs/study-data
names=()
study() {
  name=$1; shift; names+=("$data/$name")
  "$bin" study "$@" --jobs "$jobs" --quiet --out "$data/$name" > /dev/null
  echo "study $name: done"
}

# A resolution of the paper's case with its time step (c_s dt / l fixed), the settling
# ramp and the average over the same times: 4.5 s simulated, the last 0.3 s averaged.
res='numerics.spacing:numerics.dt:numerics.steps:start.settle_steps:output.average_last'
paper_res="$res=0.02:0.006:750:150:50,0.01:0.003:1500:300:100,0.005:0.0015:3000:600:200"
# The paper's resolution on the same schedule.
paper_l01='numerics.steps=1500'

# The wall models (flat; corrected with Poisson-disk dummies and relaxation; corrected
# with dummies on a grid) at three resolutions of the paper's case.
study paper-models-resolution cases/hydrostatic_circle.toml \
  --sweep 'wall.model:wall.correction.arrangement=flat:poisson,corrected:poisson,corrected:uniform_grid' \
  --sweep "$paper_res" --starts 3
# The corrected model's wall terms on the paper's circle and the tight circle (r = 15 l).
study paper-correction-terms cases/hydrostatic_circle.toml --set "$paper_l01" \
  --sweep 'wall.model:wall.correction_terms=flat:density,corrected:density,corrected:scaled,corrected:measured' --starts 3
study tight-correction-terms cases/hydrostatic_circle_tight.toml \
  --sweep 'wall.model:wall.correction_terms=flat:density,corrected:density,corrected:scaled,corrected:measured' --starts 3
# The C_m grid's spacing and the relaxation of the dummies (paper's case).
study paper-cm-grid cases/hydrostatic_circle.toml --set "$paper_l01" \
  --sweep 'wall.correction.grid_spacing=0.25,0.5,1.0' --starts 3
study paper-relaxation cases/hydrostatic_circle.toml --set "$paper_l01" \
  --sweep 'wall.correction.surface_iterations:wall.correction.volume_iterations=100:100,1000:1000,3000:3000' --starts 3
# The PPE: solver and preconditioner at three sizes (three repeats for the timing
# medians), then the tolerance.
study paper-ppe-solver cases/hydrostatic_circle.toml \
  --sweep 'numerics.ppe.method:numerics.ppe.preconditioner=cg:jacobi,cg:ic0,cholesky:none' \
  --sweep "$paper_res" --repeat 3
study paper-ppe-tolerance cases/hydrostatic_circle.toml --set "$paper_l01" \
  --sweep 'numerics.ppe.tolerance=1e-6,1e-8,1e-10' --starts 3
# The time step (the same simulated time and averaging window).
study paper-dt cases/hydrostatic_circle.toml \
  --sweep 'numerics.dt:numerics.steps:start.settle_steps:output.average_last=0.003:1500:300:100,0.0015:3000:600:200' --starts 3
# The 3D sphere at two resolutions (r = 10 l and 15 l), both wall models.
study sphere-models-resolution cases/hydrostatic_sphere.toml \
  --sweep 'wall.model=flat,corrected' --sweep 'numerics.spacing=0.02,0.0133' --starts 2
# The 2D dam break at three resolutions (L/20, L/40, L/80; dt with l, the same 0.3 s).
study dam-break-resolution cases/dam_break_2d.toml \
  --sweep 'wall.model=flat,corrected' \
  --sweep 'numerics.spacing:numerics.dt:numerics.steps=0.0073:4e-4:750,0.00365:2e-4:1500,0.001825:1e-4:3000'

# The plots and logs in the study directories are not committed (.gitignore): the report
# copies the plots into docs/figures/study/.
"$bin" study --report "${names[@]}" -o docs/accuracy-vs-time.md --figures docs/figures/study \
  --preface docs/accuracy-vs-time.preface.md > /dev/null
echo "docs/accuracy-vs-time.md written"
