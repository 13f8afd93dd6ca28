#!/usr/bin/env bash
# The Docker smoke test: builds the image (scripts/docker_build.sh: the base image if missing, the wheelhouse),
# starts docker/compose.yaml (postgres, api, worker, dask-scheduler, dask-worker-1, dask-worker-2) under a project
# name of its own, submits a tiny calibration over HTTP on 127.0.0.1, waits for two evaluations, checks that
# each ran on one of the two Dask workers, and tears the stack down (volumes included), whatever happened.
# Real parts only: the API, PostgreSQL, the Dask cluster and Yade. Run as root on Debian 12 (it installs
# docker.io, docker-compose and debootstrap when missing, and starts dockerd when no daemon answers).
#
# Exit status: 0 passed; 1 a failure of the build or of the smoke test (its message says what); 77 NOT RUN, when
# no Docker daemon could start at all on this machine (no root, no privileges for dockerd): .ci/run reports
# that loudly and keeps pytest's verdict.
#
# Environment: DEMCAL_SMOKE_TIMEOUT_S (the wait for the two evaluations, default 900), DEMCAL_IMAGE
# (default demcal:latest), DEMCAL_SMOKE_KEEP_DOCKERD=1 (leave a dockerd this script started running).
set -euo pipefail
cd "$(dirname "$0")/.."
NOT_RUN=77
EVALUATIONS=2
TIMEOUT_S="${DEMCAL_SMOKE_TIMEOUT_S:-900}"
export DEMCAL_IMAGE="${DEMCAL_IMAGE:-demcal:latest}"
PROJECT="demcal-smoke-$$"
LOGS=var/docker-smoke
mkdir -p "$LOGS" 2>/dev/null || LOGS=$(mktemp -d /tmp/demcal-docker-smoke-XXXXXX)
STARTED=$SECONDS
PHASE_START=$SECONDS
TIMES=()
STARTED_DOCKERD=""
COMPOSE_UP=""

phase() {  # phase NAME: closes the running phase's clock under NAME
  TIMES+=("$(printf '%-28s %5d s' "$1" $((SECONDS - PHASE_START)))")
  PHASE_START=$SECONDS
}
not_run() {
  printf '\n%s\n' "################################################################################" >&2
  printf '### Docker smoke test NOT RUN: no Docker daemon could start (%s)\n' "$1" >&2
  printf '%s\n\n' "################################################################################" >&2
  exit "$NOT_RUN"
}
fail() { echo "docker smoke test FAILED: $*" >&2; exit 1; }

compose() { "${COMPOSE[@]}" -p "$PROJECT" -f docker/compose.yaml "$@"; }

finish() {
  local status=$?
  set +e
  if [ -n "$COMPOSE_UP" ]; then
    if [ "$status" -ne 0 ]; then
      echo "--- the containers' logs (last 150 lines each) ---" >&2
      compose ps >&2
      compose logs --no-color --tail=150 >&2
    fi
    compose down -v --remove-orphans >"$LOGS/down.log" 2>&1 || { echo "compose down failed:" >&2; cat "$LOGS/down.log" >&2; }
    phase "tear-down"
  fi
  if [ -n "$STARTED_DOCKERD" ] && [ "${DEMCAL_SMOKE_KEEP_DOCKERD:-}" != 1 ]; then
    kill "$STARTED_DOCKERD" 2>/dev/null && wait "$STARTED_DOCKERD" 2>/dev/null
  fi
  if [ "${#TIMES[@]}" -gt 0 ]; then
    echo "--- docker smoke test times ---"
    printf '%s\n' "${TIMES[@]}"
    printf '%-28s %5d s\n' "total" $((SECONDS - STARTED))
  fi
  if [ "$status" -eq 0 ]; then echo "docker smoke test passed"; fi
  exit "$status"
}
trap finish EXIT

# --- Docker: the tools, a daemon, compose ---------------------------------------------------------------------
MISSING=""
command -v docker >/dev/null 2>&1 || MISSING="$MISSING docker.io"
command -v dockerd >/dev/null 2>&1 || MISSING="$MISSING docker.io"
docker compose version >/dev/null 2>&1 || command -v docker-compose >/dev/null 2>&1 || MISSING="$MISSING docker-compose"
command -v debootstrap >/dev/null 2>&1 || MISSING="$MISSING debootstrap"
if [ -n "$MISSING" ]; then
  [ "$(id -u)" -eq 0 ] || not_run "not root, and missing:$MISSING"
  echo "installing:$MISSING"
  apt-get update -qq
  # shellcheck disable=SC2086  # a list of package names
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $MISSING >"$LOGS/apt.log" 2>&1 \
    || { tail -n 20 "$LOGS/apt.log" >&2; fail "apt-get install$MISSING"; }
fi
if ! docker info >/dev/null 2>&1; then
  [ "$(id -u)" -eq 0 ] || not_run "no daemon answers and this user ($(id -un)) cannot start dockerd"
  echo "starting dockerd (log: $LOGS/dockerd.log)"
  dockerd >"$LOGS/dockerd.log" 2>&1 &
  STARTED_DOCKERD=$!
  for _ in $(seq 60); do
    docker info >/dev/null 2>&1 && break
    kill -0 "$STARTED_DOCKERD" 2>/dev/null || { STARTED_DOCKERD=""; not_run "dockerd exited: $(tail -n 3 "$LOGS/dockerd.log" | tr '\n' ' ')"; }
    sleep 1
  done
  docker info >/dev/null 2>&1 || not_run "dockerd did not answer within 60 s: $(tail -n 3 "$LOGS/dockerd.log" | tr '\n' ' ')"
fi
if docker compose version >/dev/null 2>&1; then COMPOSE=(docker compose); else COMPOSE=(docker-compose); fi
echo "docker: server $(docker version -f '{{.Server.Version}}'), compose: $("${COMPOSE[@]}" version --short 2>/dev/null || echo '?')"
phase "docker daemon and tools"

# --- Build --------------------------------------------------------------------------------------------------------
bash scripts/docker_base_image.sh || fail "making the base image"
phase "base image"
echo "building the image (a first build downloads Yade and its dependencies, some 490 MB, and takes minutes; log: $LOGS/build.log)"
bash scripts/docker_build.sh >"$LOGS/build.log" 2>&1 || { tail -n 40 "$LOGS/build.log" >&2; fail "building the image (log: $LOGS/build.log)"; }
grep -E '^(wheelhouse|image|Successfully tagged)' "$LOGS/build.log" || true
phase "wheelhouse and image build"

# --- The stack ----------------------------------------------------------------------------------------------------
DEMCAL_PORT=$(python3 -c "import socket; s = socket.socket(); s.bind(('127.0.0.1', 0)); print(s.getsockname()[1])")
export DEMCAL_PORT
URL="http://127.0.0.1:$DEMCAL_PORT"
COMPOSE_UP=1
compose up -d >"$LOGS/up.log" 2>&1 || { cat "$LOGS/up.log" >&2; fail "compose up"; }
echo "compose project $PROJECT up; the API on $URL"
# Only loopback: no container of the project publishes a port on any other address.
PUBLISHED=$(docker ps --filter "label=com.docker.compose.project=$PROJECT" --format '{{.Names}} {{.Ports}}')
echo "$PUBLISHED" | grep -q "127.0.0.1:$DEMCAL_PORT->8000/tcp" || fail "the API's port is not 127.0.0.1:$DEMCAL_PORT: $PUBLISHED"
if echo "$PUBLISHED" | grep -E -q '(0\.0\.0\.0|::|\[::\]):[0-9]+->'; then fail "a port is published beyond loopback: $PUBLISHED"; fi

# The API's health (the API migrates PostgreSQL first), then the Dask cluster's two workers.
python3 - "$URL" <<'EOF' || fail "the API's /health"
import json, sys, time, urllib.request
url, deadline, last = sys.argv[1], time.monotonic() + 300, None
while time.monotonic() < deadline:
    try:
        with urllib.request.urlopen(f"{url}/health", timeout=5) as response:
            health = json.load(response)
        break
    except Exception as error:  # not up yet
        last = error
        time.sleep(2)
else:
    sys.exit(f"waited 300 s for {url}/health to answer 200: last {last!r}")
print(f"/health: {health}")
if health["database"]["backend"] != "postgresql":
    sys.exit(f"the API does not use the compose file's PostgreSQL: {health}")
# The workers' executor, as the API's settings name it: the stack's scheduler.
if health["executor"] != {"kind": "dask", "scheduler": "tcp://dask-scheduler:8786"}:
    sys.exit(f"/health does not name the stack's Dask scheduler: {health}")
EOF
WORKERS=""
for _ in $(seq 90); do
  WORKERS=$(compose exec -T dask-scheduler python -c "
from distributed import Client
with Client('tcp://127.0.0.1:8786', timeout=10) as client:
    print(' '.join(sorted(w['name'] for w in client.scheduler_info()['workers'].values())))" 2>/dev/null || true)
  [ "$WORKERS" = "dask-worker-1 dask-worker-2" ] && break
  sleep 2
done
[ "$WORKERS" = "dask-worker-1 dask-worker-2" ] \
  || fail "waited 180 s for the Dask scheduler to have dask-worker-1 and dask-worker-2; it has: '${WORKERS}'"
echo "Dask scheduler's workers: $WORKERS"
phase "stack up (health, Dask)"

# --- A tiny calibration through the API ---------------------------------------------------------------------------
API_KEY=$(compose exec -T api demcal-admin create-key --team smoke | tr -d '\r') || fail "demcal-admin create-key"
[ -n "$API_KEY" ] || fail "demcal-admin create-key printed no key"
# The lab test: Yade's own curve (tiny preset, σ3 = 1 MPa, Em 50 GPa, φb 18°; every 8th point), in
# docker/smoke/lab_tiny_1MPa.csv. Em and φb free, two evaluations.
DEMCAL_API_KEY="$API_KEY" python3 - "$URL" "$EVALUATIONS" "$TIMEOUT_S" <<'EOF' || fail "the calibration through the API"
import csv, json, os, sys, time, urllib.error, urllib.request
url, evaluations_wanted, timeout_s = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
headers = {"X-API-Key": os.environ["DEMCAL_API_KEY"], "Content-Type": "application/json"}
WORKERS = {"dask-worker-1", "dask-worker-2"}


def call(method, path, body=None):
    request = urllib.request.Request(f"{url}{path}", method=method, headers=headers,
                                     data=None if body is None else json.dumps(body).encode())
    try:
        with urllib.request.urlopen(request, timeout=30) as response:
            return response.status, json.load(response)
    except urllib.error.HTTPError as error:
        sys.exit(f"{method} {path}: HTTP {error.code}: {error.read().decode()[:2000]}")


with open("docker/smoke/lab_tiny_1MPa.csv", newline="") as handle:
    rows = [[float(value) for value in row] for row in list(csv.reader(handle))[1:]]
lab_test = {"confining_pressure_mpa": 1.0, "axial_strain": [r[0] for r in rows],
            "deviatoric_stress_mpa": [r[1] for r in rows], "volumetric_strain": [r[2] for r in rows]}
status, created = call("POST", "/calibrations", {
    "name": "docker smoke test",
    "tests": [lab_test],
    "parameters": {"em_gpa": {"lower": 5, "upper": 120, "start": 38.9},
                   "phi_b_deg": {"lower": 10, "upper": 50, "start": 31.4}},
    "optimizer": {"max_evaluations": evaluations_wanted},
    "sample": {"preset": "tiny"},
})
assert status == 202, (status, created)
location = created["url"]
print(f"submitted: {location}")
started, deadline = time.monotonic(), time.monotonic() + timeout_s
while True:
    _, calibration = call("GET", location)
    _, page = call("GET", f"{location}/evaluations")
    if len(page["items"]) >= evaluations_wanted:
        break
    if calibration["status"] not in ("queued", "running"):
        sys.exit(f"the calibration ended {calibration['status']} ({calibration['status_reason']}) with "
                 f"{len(page['items'])} of {evaluations_wanted} evaluations")
    if time.monotonic() > deadline:
        sys.exit(f"waited {timeout_s:.0f} s for {evaluations_wanted} evaluations of {location}: "
                 f"{len(page['items'])} stored, status {calibration['status']}")
    time.sleep(3)
print(f"{evaluations_wanted} evaluations in {time.monotonic() - started:.0f} s")
problems = []
for evaluation in page["items"]:
    for test in evaluation["tests"]:
        diagnostics = test["diagnostics"]
        print(f"  evaluation {evaluation['index']}: {evaluation['parameters']} {evaluation['status']} "
              f"r2 {evaluation['r2']}; σ3 {test['confining_pressure_mpa']} MPa ran on "
              f"{diagnostics.get('dask_worker')} (host {diagnostics.get('host')}) in {test['duration_s']:.1f} s")
        if evaluation["status"] != "succeeded":
            problems.append(f"evaluation {evaluation['index']} {evaluation['status']}: {evaluation['failure_reason']}")
        if diagnostics.get("dask_worker") not in WORKERS or not diagnostics.get("host"):
            problems.append(f"evaluation {evaluation['index']}'s test did not run on a Dask worker of the stack: "
                            f"dask_worker {diagnostics.get('dask_worker')!r}, host {diagnostics.get('host')!r}")
if problems:
    sys.exit("\n".join(problems))
EOF
# Nothing failed quietly on the way: no traceback in the logs of the worker and the Dask workers (a task's thread
# that died, say, leaves the evaluation fine and only its log tells).
compose logs --no-color worker dask-worker-1 dask-worker-2 >"$LOGS/workers.log" 2>&1
if grep -q 'Traceback' "$LOGS/workers.log"; then
  grep -B 2 -A 12 'Traceback' "$LOGS/workers.log" | head -n 60 >&2
  fail "a traceback in the logs of the worker or the Dask workers (above; all of them in $LOGS/workers.log)"
fi
phase "calibration: $EVALUATIONS evaluations"
