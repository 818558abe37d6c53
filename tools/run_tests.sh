#!/usr/bin/env bash
# Set up the environment if needed, then run the test suite.
#   bash tools/run_tests.sh [pytest options]   (prints the 15 slowest tests)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash tools/setup_env.sh
VENV="${PAVER_VENV:-$ROOT/.venv}"
exec "$VENV/bin/python" -m pytest tests -q --durations=15 "$@"
