#!/usr/bin/env bash
# Builds the demcal image (tag: $DEMCAL_IMAGE, default demcal:latest) that every service of docker/compose.yaml
# runs: the base image (scripts/docker_base_image.sh) if missing, the wheelhouse, then `docker build`.
#
# pip, offline: the host's pip (its index, CA bundle and find-links, as configured here) downloads or builds
# wheels of demcal's runtime dependencies, and of its build backend, into var/wheelhouse/; the image installs
# from that folder with --no-index. Why not the index inside the build (with the host's CA bundle as a build
# secret)? The image build then needs no network for Python packages, no certificate and no BuildKit (Debian's
# docker.io and docker-compose 1.29 build with the classic builder, which has no secrets); the image never sees
# the host's certificates; and the exact wheels are in one folder that can be kept, diffed or copied to a
# machine with no index at all: the same wheelhouse makes the same image.
set -euo pipefail
cd "$(dirname "$0")/.."
IMAGE="${DEMCAL_IMAGE:-demcal:latest}"
BASE="${DEMCAL_BASE_IMAGE:-demcal-base:bookworm}"
WHEELHOUSE=var/wheelhouse

DEMCAL_BASE_IMAGE="$BASE" bash scripts/docker_base_image.sh

# A Python 3.11 pip with the host's configuration picks the image's wheels (Debian 12's python3.11, glibc 2.36):
# demcal's .venv when there is one, else python3's pip (Debian's python3-pip, installed when missing).
if [ -x .venv/bin/python ]; then
  PIP=(.venv/bin/python -m pip)
elif python3 -m pip --version >/dev/null 2>&1; then
  PIP=(python3 -m pip)
else
  DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends python3-pip
  PIP=(/usr/bin/python3 -m pip)
fi
"${PIP[@]}" --version | grep -q 'python 3\.11' || { echo "docker_build.sh: the wheelhouse needs a Python 3.11 pip" >&2; exit 1; }
mkdir -p "$WHEELHOUSE"
python3 - >"$WHEELHOUSE/wanted.new" <<'EOF'
import tomllib
with open("pyproject.toml", "rb") as handle:
    project = tomllib.load(handle)
print("\n".join([*project["project"]["dependencies"], *project["build-system"]["requires"], "wheel"]))
EOF
if [ -s "$WHEELHOUSE/requirements.txt" ] && cmp -s "$WHEELHOUSE/wanted.new" "$WHEELHOUSE/wanted.txt" \
   && [ "${DEMCAL_WHEELHOUSE_REFRESH:-}" != 1 ]; then
  rm "$WHEELHOUSE/wanted.new"
  echo "wheelhouse $WHEELHOUSE: up to date with pyproject.toml ($(wc -l <"$WHEELHOUSE/requirements.txt") packages;" \
    "DEMCAL_WHEELHOUSE_REFRESH=1 resolves again)"
else
  mv "$WHEELHOUSE/wanted.new" "$WHEELHOUSE/wanted.txt"
  rm -f "$WHEELHOUSE/requirements.txt"
  echo "wheelhouse $WHEELHOUSE: demcal's runtime dependencies and build backend, with the host's pip"
  # (pip's warnings about this machine's extra index folders that lack a package are left out.)
  "${PIP[@]}" wheel --quiet --wheel-dir "$WHEELHOUSE" -r "$WHEELHOUSE/wanted.txt" \
    2> >(grep -v 'is neither a file nor a directory' >&2)
  # What the image installs: exactly this resolution's wheels (name==version), whatever else the folder holds.
  "${PIP[@]}" install --quiet --dry-run --ignore-installed --no-index --find-links "$WHEELHOUSE" \
    --report "$WHEELHOUSE/report.json" -r "$WHEELHOUSE/wanted.txt"
  python3 - <<'EOF'
import json
with open("var/wheelhouse/report.json") as handle:
    report = json.load(handle)
pins = sorted(f"{item['metadata']['name']}=={item['metadata']['version']}" for item in report["install"])
with open("var/wheelhouse/requirements.txt", "w") as handle:
    handle.write("\n".join(pins) + "\n")
print(f"wheelhouse: {len(pins)} packages pinned in var/wheelhouse/requirements.txt")
EOF
  rm -f "$WHEELHOUSE/report.json"
fi

echo "docker build -t $IMAGE (base $BASE)"
docker build --build-arg "BASE=$BASE" -t "$IMAGE" -f docker/Dockerfile .
echo "image $IMAGE: $(docker image inspect -f '{{.Size}}' "$IMAGE" | awk '{printf "%.0f MB", $1 / 1e6}')"
