#!/usr/bin/env bash
# The README's main job: environment, the built-in demo (2 training scenes x 4
# keyframes, 2 validation scenes x 3, each its own layout), a short PAVER
# pretraining on CPU validated on the other scenes, and a picture of the
# targets.
#   bash tools/run_demo.sh [train.py options, e.g. --cfg-options train_cfg.max_epochs=2]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash tools/setup_env.sh
PY="${PAVER_VENV:-$ROOT/.venv}/bin/python"
DEMO=data/paver_demo
CONFIG=configs/paver/paver_vad-tiny_1xb1-1e_paver-demo.py
WORK=work_dirs/paver_demo

echo "[demo 1/4] demo scenes -> $DEMO"
# A demo of an older layout (one scene in both splits) is rendered again.
if [[ -f "$DEMO/demo_meta.json" ]] && "$PY" -c "import json, sys; sys.exit(
    json.load(open('$DEMO/demo_meta.json')).get('format') != 'paver-demo/2')"; then
  echo "  already there (delete $DEMO to render it again)"
else
  "$PY" tools/create_demo_data.py --out "$DEMO"
fi
echo "[demo 2/4] VAD-format info files (nuscenes-devkit; train / val by scene)"
"$PY" tools/create_data.py --root "$DEMO" --version v1.0-mini --out-dir "$DEMO"
echo "[demo 3/4] pretraining: $CONFIG"
"$PY" tools/train.py "$CONFIG" --work-dir "$WORK" "$@"
echo "[demo 4/4] target picture"
"$PY" tools/visualize_targets.py --info "$DEMO/vad_nuscenes_infos_temporal_train.pkl" \
  --data-root "$DEMO" --out-dir "$WORK/targets" --max-samples 1 --camera

ckpt=$(cat "$WORK/last_checkpoint" 2>/dev/null || true)
log=$(ls -t "$WORK"/*/*.log 2>/dev/null | head -n 1 || true)
pic=$(ls -t "$WORK"/targets/*.png 2>/dev/null | head -n 1 || true)
echo
echo "PAVER demo done."
echo "  checkpoint: ${ckpt:-none written}"
echo "  log:        ${log:-none written}"
echo "  pictures:   ${pic:-none written} (targets), $WORK/paver_vis/ (targets and predictions)"
echo "  export the encoder for VAD: $PY tools/export_encoder.py ${ckpt:-CKPT} --out $WORK/paver_vad-tiny_encoder.pth --target vad-tiny"
echo "  where the weights moved: $PY tools/analysis/checkpoint_dynamics.py $WORK/epoch_0.pth ${ckpt:-CKPT} $WORK/paver_vad-tiny_encoder.pth --out $WORK/checkpoint_dynamics"
