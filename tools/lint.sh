#!/usr/bin/env bash
# flake8, isort --check and yapf --diff over the tree, as CI runs them.
#   bash tools/lint.sh          # check (exit 1 on any finding)
#   bash tools/lint.sh --fix    # rewrite imports and formatting in place
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
VENV="${PAVER_VENV:-$ROOT/.venv}"
PATHS=(projects tools tests configs setup.py)
if [[ "${1:-}" == "--fix" ]]; then
  "$VENV/bin/python" -m isort "${PATHS[@]}"
  "$VENV/bin/python" -m yapf -r -i -p "${PATHS[@]}"
fi
status=0
echo "[lint] flake8"; "$VENV/bin/python" -m flake8 "${PATHS[@]}" || status=1
echo "[lint] isort --check"
"$VENV/bin/python" -m isort --check-only --diff "${PATHS[@]}" || status=1
echo "[lint] yapf --diff"
"$VENV/bin/python" -m yapf -r -d -p "${PATHS[@]}" || status=1
if [[ $status -ne 0 ]]; then
  echo "[lint] failed: run 'bash tools/lint.sh --fix', then fix what flake8 lists" >&2
fi
exit $status
