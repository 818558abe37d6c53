#!/usr/bin/env bash
# Mutation testing of one core module against the tests that cover it
# (cosmic-ray; not part of the test suite, not run by CI).
#   bash tools/mutation_test.sh MODULE [SOURCE_FILE...]
# MODULE: ops | structures | evaluation | transfer | transforms | analysis
# (the table below names each one's source files and covering tests);
# SOURCE_FILE limits the run to some of the module's files, whose own tests
# then run first; tools/mutation/summary.py adds up several sessions (one
# file each, each in its own $PAVER_MUTATION_DIR, two at once on two cores).
# Needs cosmic-ray: $PAVER_VENV/bin/python -m pip install -r
# requirements/mutation.txt. The run works on a copy of the tree (tracked and
# untracked, not ignored, files) in $PAVER_MUTATION_DIR (default
# /tmp/paver-mutation-MODULE), so the checkout is never left mutated; the
# session database and the report (summary.txt, survivors.txt) stay there.
# The score excludes the mutants listed in tools/mutation/equivalent.md.
# Operators: tools/mutation/operators.toml (which of cosmic-ray's are run).
# PAVER_MUTATION_INIT_ONLY=1: stop after counting the mutants.
# PAVER_MUTATION_SAMPLE=N (PAVER_MUTATION_SEED=S): run a seeded random
# sample of N of the mutants (tools/mutation/sample.py), for a module whose
# full run takes too long; the summary counts the others as not sampled.
# PAVER_MUTATION_ONLY=SURVIVORS.txt: rerun only an earlier run's survivors
# (its survivors.txt) against the tests as they are now.
set -euo pipefail
# The whole script is one block, read before it runs: bash reads a script
# as it goes, so an edit of this file during a run (writing tests while a
# long run goes on) would otherwise run the rest of the edited text.
{
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${PAVER_VENV:-$ROOT/.venv}"
PY="$VENV/bin/python"
MODULE="${1:?usage: tools/mutation_test.sh MODULE [SOURCE_FILE...]}"
shift
P=projects/paver
T=tests
TR=$T/test_datasets/test_transforms
# TESTS: the covering tests, fastest and most specific first (pytest -x
# stops a killed mutant at its first failure); the few slow ones whose
# checks the faster ones repeat are deselected (named below).
DS=--deselect
case "$MODULE" in
  ops)
    SOURCES=($P/ops/ray_traversal.py $P/ops/evidence_map.py
      $P/ops/return_rules.py $P/ops/ground_estimate.py
      $P/ops/action_rollout.py $P/ops/action_targets.py
      $P/ops/occ3d_grid.py)
    # The kernels run as Python (NUMBA_DISABLE_JIT=1): the same results
    # (the suite passes so), and no 20-40 s compile per mutant. Left out:
    # the real-sweep and 20,000-ray comparisons with the exact reference
    # (minutes without the JIT; the hand-built tie cases and the whole-map
    # stress comparison stay).
    export NUMBA_DISABLE_JIT=1
    TESTS=($T/test_ops/test_occ3d_grid.py
      $T/test_ops/test_evidence_map.py $T/test_ops/test_return_rules.py
      $T/test_ops/test_evidence_map_ties.py $TR/test_paver_action_targets.py
      $TR/test_action_sampler.py
      $DS $T/test_ops/test_evidence_map.py::test_kernel_matches_reference_on_real_sweep
      $DS $T/test_ops/test_evidence_map_ties.py::test_stress_rays_match_the_exact_reference)
    # A mutant that loops forever in a kernel is stopped here (the
    # unmutated run of these tests takes about 90 s on a busy 2-core box).
    TIMEOUT=240 ;;
  structures)
    SOURCES=($P/structures/bev_grid.py $P/structures/paver_targets.py
      $P/structures/carla_frames.py $P/structures/conventions.py
      $P/structures/occupancy.py)
    # Left out: the config-driven model builds (grid_follows_config).
    TESTS=($T/test_structures/test_carla_frames.py
      $T/test_structures/test_bev_grid.py
      $T/test_structures/test_bev_grid_ops.py
      $T/test_structures/test_paver_targets.py
      $T/test_structures/test_package_imports.py
      $TR/test_paver_load_b2d_points.py $TR/test_paver_action_targets.py
      $T/test_dataset_converters/test_b2d_converter.py
      $T/test_datasets/test_paver_b2d_dataset.py
      $T/test_visualization/test_bev_drawing.py
      $T/test_ops/test_occ3d_grid.py $TR/test_paver_load_occ3d_labels.py
      $T/test_evaluation/test_paver_occ_metric.py)
    TIMEOUT=300 ;;
  evaluation)
    SOURCES=($P/evaluation/stats.py $P/evaluation/paver_metric.py
      $P/evaluation/paver_occ_metric.py)
    # Left out: the two-process gloo run (its single-process twin stays).
    TESTS=($T/test_evaluation/test_eval_stats.py
      $T/test_evaluation/test_paver_metric.py
      $T/test_evaluation/test_paver_occ_metric.py
      $DS $T/test_evaluation/test_paver_metric.py::test_metric_one_vs_two_gloo_processes)
    TIMEOUT=300 ;;
  transfer)
    SOURCES=($P/transfer/encoder_keys.py $P/transfer/contract.py
      $P/transfer/export.py)
    # Fast first: the key schema and contract tables, then the exports and
    # the downstream-config reader (contract_from_mmcv1_config).
    TESTS=($T/test_transfer/test_spec_details.py
      $T/test_transfer/test_encoder_keys.py
      $T/test_transfer/test_contract.py $T/test_transfer/test_targets.py
      $T/test_transfer/test_export.py $T/test_transfer/test_inspection.py
      $T/test_transfer/test_export_digests.py
      $T/test_transfer/test_downstream_check.py
      $T/test_transfer/test_genad_target.py)
    TIMEOUT=600 ;;
  transforms)
    SOURCES=($P/datasets/transforms/*.py)
    # Left out: the real-frame target step and the real DataLoader run.
    TESTS=($TR/test_paver_action_targets.py $TR/test_action_sampler.py
      $TR/test_paver_pack_3d_inputs.py $TR/test_lidar_evidence_transform.py
      $TR/test_paver_load_b2d_points.py $TR/test_paver_multi_view_scale_pad.py
      $TR/test_paver_load_points_from_file.py
      $TR/test_paver_load_multi_view_image_from_files.py
      $TR/test_paver_pseudo_lidar_from_depth.py
      $TR/test_paver_load_occ3d_labels.py
      $DS $TR/test_paver_action_targets.py::test_whole_target_step_on_the_real_frame
      $DS $TR/test_action_sampler.py::test_real_dataloader_noise_is_per_epoch_whatever_the_workers)
    TIMEOUT=600 ;;
  analysis)
    # The statistics of the downstream and input analyses.
    A=$P/analysis
    TA=$T/test_analysis
    SOURCES=($A/downstream/planning_tails.py $A/downstream/trajectories.py
      $A/downstream/checkpoint_dynamics.py $A/inputs/depth_audit.py)
    TESTS=($TA/test_downstream/test_planning_tails.py
      $TA/test_downstream/test_metric_trajectories.py
      $TA/test_downstream/test_checkpoint_dynamics.py
      $TA/test_inputs/test_depth_audit.py)
    TIMEOUT=300 ;;
  *)
    echo "tools/mutation_test.sh: unknown MODULE '$MODULE' (ops, structures," \
      "evaluation, transfer, transforms, analysis)" >&2
    exit 2 ;;
esac
if [[ $# -gt 0 ]]; then
  for f in "$@"; do
    if [[ " ${SOURCES[*]} " != *" $f "* ]]; then
      echo "tools/mutation_test.sh: $f is not a source file of '$MODULE'" \
        "(${SOURCES[*]})" >&2
      exit 2
    fi
  done
  SOURCES=("$@")
  # The named files' own tests (a test file whose name holds the source
  # file's stem) run first: pytest -x stops a killed mutant at its first
  # failure, and a survivor runs every test, so the order changes no
  # outcome, only the time (one file per session is the fastest).
  OWN=() OTHER=() DESELECTED=()
  for ((i = 0; i < ${#TESTS[@]}; i++)); do
    t="${TESTS[i]}"
    if [[ "$t" == "$DS" ]]; then
      DESELECTED+=("$t" "${TESTS[i + 1]}")
      i=$((i + 1))
      continue
    fi
    own=0
    for f in "${SOURCES[@]}"; do
      stem="$(basename "$f" .py)"
      [[ "$(basename "$t")" == *"$stem"* ]] && own=1
    done
    if [[ $own == 1 ]]; then OWN+=("$t"); else OTHER+=("$t"); fi
  done
  TESTS=("${OWN[@]}" "${OTHER[@]}" "${DESELECTED[@]}")
fi
if ! "$PY" -c 'import cosmic_ray' 2>/dev/null; then
  echo "tools/mutation_test.sh: cosmic-ray missing in $VENV: run" \
    "$PY -m pip install -r requirements/mutation.txt" >&2
  exit 2
fi
WORK="${PAVER_MUTATION_DIR:-/tmp/paver-mutation-$MODULE}"
rm -rf "$WORK"
mkdir -p "$WORK/tree"
(cd "$ROOT" && git ls-files -co --exclude-standard -z |
  xargs -0 tar -cf - --no-recursion 2>/dev/null) | tar -xf - -C "$WORK/tree"
# The tests find the real nuScenes frame next to the checkout, not the copy.
export PAVER_NUSCENES_DEMO="${PAVER_NUSCENES_DEMO:-$ROOT/../shared/data/nuscenes_demo}"
cd "$WORK/tree"
{
  echo '[cosmic-ray]'
  printf 'module-path = ['
  printf '"%s", ' "${SOURCES[@]}"
  echo ']'
  # cosmic-ray's own limit only catches a hung client (the server's below).
  echo "timeout = $((TIMEOUT + 60)).0"
  echo 'excluded-modules = []'
  printf 'test-command = "%s tools/mutation/pytest_client.py' "$PY"
  printf ' -x -q --no-header --tb=line -p no:warnings'
  printf ' %s' "${TESTS[@]}"
  echo '"'
  echo
  echo '[cosmic-ray.distributor]'
  echo 'name = "local"'
  echo
  cat tools/mutation/operators.toml
} >"$WORK/config.toml"
DB="$WORK/session.sqlite"
CR="$VENV/bin"
echo "[mutation] $MODULE: ${SOURCES[*]}"
echo "[mutation] tests: ${TESTS[*]} (work folder $WORK)"
"$CR/cosmic-ray" init "$WORK/config.toml" "$DB"
"$CR/cr-filter-operators" "$DB" "$WORK/config.toml"
if [[ -n "${PAVER_MUTATION_ONLY:-}" ]]; then
  "$PY" "$ROOT/tools/mutation/sample.py" "$DB" 0 --only "$PAVER_MUTATION_ONLY"
elif [[ -n "${PAVER_MUTATION_SAMPLE:-}" ]]; then
  "$PY" "$ROOT/tools/mutation/sample.py" "$DB" "$PAVER_MUTATION_SAMPLE" \
    --seed "${PAVER_MUTATION_SEED:-0}"
fi
if [[ "${PAVER_MUTATION_INIT_ONLY:-0}" == 1 ]]; then
  "$PY" "$ROOT/tools/mutation/summary.py" "$DB"
  exit 0
fi
# One warm process holds the heavy imports and forks a fresh pytest per
# mutant (tools/mutation/pytest_server.py); cosmic-ray's test command is its
# client. The server stops a run at $TIMEOUT s (reported as timed out).
export PAVER_MUTATION_SOCKET="$WORK/pytest.sock"
export PAVER_MUTATION_TIMEOUT="$TIMEOUT"
nice -n 10 "$PY" tools/mutation/pytest_server.py "$PAVER_MUTATION_SOCKET" \
  >"$WORK/server.log" 2>&1 &
SERVER=$!
trap 'kill "$SERVER" 2>/dev/null || true' EXIT
for _ in $(seq 1 300); do
  [[ -S "$PAVER_MUTATION_SOCKET" ]] && break
  kill -0 "$SERVER" 2>/dev/null || { cat "$WORK/server.log" >&2; exit 1; }
  sleep 1
done
# Unmutated tree first: a failing baseline would count every mutant killed.
if ! "$CR/cosmic-ray" baseline "$WORK/config.toml"; then
  echo "[mutation] the covering tests fail on the unmutated tree" >&2
  exit 1
fi
"$CR/cosmic-ray" exec "$WORK/config.toml" "$DB"
"$PY" "$ROOT/tools/mutation/summary.py" "$DB" \
  --equivalent "$ROOT/tools/mutation/equivalent.md" \
  --survivors "$WORK/survivors.txt" | tee "$WORK/summary.txt"
exit
}
