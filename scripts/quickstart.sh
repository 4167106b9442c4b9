#!/usr/bin/env bash
# The README's quick start, command 1 (after `make setup`): start `wetdem up` on the
# embedded defaults (SQLite in wetdem-data/, local workers), submit the paper's sweep,
# wait with progress, and write its summary table and plots. Stops the service at the end.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-.venv/bin}
DATA=${WETDEM_DATA_DIR:-wetdem-data}
PORT=${WETDEM_PORT:-8000}
URL="http://127.0.0.1:${PORT}"
mkdir -p "$DATA"
WORKERS=${WETDEM_WORKERS:-2}

"$BIN/wetdem" up --host 127.0.0.1 --port "$PORT" --workers "$WORKERS" --data-dir "$DATA" \
    > "$DATA/service.log" 2>&1 &
UP=$!
trap 'kill "$UP" 2>/dev/null; wait "$UP" 2>/dev/null || true' EXIT
"$BIN/python" - "$URL" <<'PY'
import sys, time, httpx
for _ in range(300):
    try:
        if httpx.get(sys.argv[1] + "/healthz", timeout=2).status_code == 200:
            sys.exit(0)
    except httpx.TransportError:
        time.sleep(0.2)
sys.exit("the service did not start; see service.log in the data directory")
PY
SWEEP=$("$BIN/wetdem" submit examples/paper_sweep.toml --url "$URL" --json \
        | "$BIN/python" -c 'import json, sys; print(json.load(sys.stdin)["id"])')
echo "submitted sweep $SWEEP; waiting (the breakage job takes about 3 minutes)" >&2
"$BIN/wetdem" wait "$SWEEP" --url "$URL"
"$BIN/wetdem" results "$SWEEP" --url "$URL" --csv > "$DATA/paper_sweep_summary.csv"
"$BIN/wetdem" results "$SWEEP" --url "$URL"
"$BIN/wetdem" plot "$SWEEP" --url "$URL" --out "$DATA/paper_sweep_plots" > /dev/null
echo "summary: $DATA/paper_sweep_summary.csv, plots: $DATA/paper_sweep_plots/" >&2
