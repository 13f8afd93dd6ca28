#!/usr/bin/env bash
# Installs demcal, starts the API and a worker on the default SQLite database
# (var/demcal.db) and submits a demo calibration: synthetic curves made with
# the thesis's Table 3.2 microparameters at the tiny preset, σ3 = 5 MPa, with
# Em and φb free. Stop the two processes with: kill $(cat var/*.pid)
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
mkdir -p var
.venv/bin/demcal-admin upgrade
export DEMCAL_API_KEY="$(.venv/bin/demcal-admin create-key --team demo)"
echo "$DEMCAL_API_KEY" >var/demo-api-key
PORT="${DEMCAL_PORT:-8000}"
URL="http://127.0.0.1:${PORT}"
nohup .venv/bin/demcal-api --port "$PORT" >var/api.log 2>&1 &
echo $! >var/api.pid
nohup .venv/bin/demcal-worker >var/worker.log 2>&1 &
echo $! >var/worker.pid
echo "making the synthetic 'experimental' curves with real Yade (about 30 s)..."
.venv/bin/python -m demcal.worker.synthetic --preset tiny --sigma3 5 --out var/demo
for _ in $(seq 50); do .venv/bin/python -c "import httpx; httpx.get('$URL/health').raise_for_status()" 2>/dev/null && break; sleep 0.2; done
SUBMITTED=$(.venv/bin/demcal --url "$URL" submit var/demo/synthetic_tiny_5MPa.csv \
  --free em:5:120:38.9 --free phi_b:10:50:31.4 --preset tiny --max-evaluations 30 --name "demo: Table 3.2, tiny")
echo "$SUBMITTED"
ID=$(echo "$SUBMITTED" | sed -E 's/^calibration ([0-9]+) .*/\1/')
echo "follow it:  DEMCAL_API_KEY=\$(cat var/demo-api-key) .venv/bin/demcal --url $URL watch $ID"
echo "       or:  curl -H \"X-API-Key: \$(cat var/demo-api-key)\" $URL/calibrations/$ID      (API docs: $URL/docs)"
echo "logs: var/api.log var/worker.log"
