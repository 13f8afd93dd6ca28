#!/usr/bin/env bash
# Installs demcal on Debian 12: Yade from Debian's packages, Python packages in .venv.
set -euo pipefail
cd "$(dirname "$0")/.."
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
# Yade for the simulations; Chromium for the browser test (Python's Playwright drives it); PostgreSQL's
# server binaries for the tests that run on PostgreSQL too, where the machine has none.
PACKAGES="yade python3-venv python3-pip chromium"
if ! command -v pg_ctl >/dev/null 2>&1 && ! ls /usr/lib/postgresql/*/bin/pg_ctl >/dev/null 2>&1; then
  PACKAGES="$PACKAGES postgresql"
fi
MISSING=""
for package in $PACKAGES; do dpkg -s "$package" >/dev/null 2>&1 || MISSING="$MISSING $package"; done
if [ -n "$MISSING" ]; then
  $SUDO apt-get update
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y --no-install-recommends $MISSING
fi
if [ ! -x .venv/bin/python ]; then python3 -m venv .venv; fi
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet -e '.[test]'
# Yade runs in Debian's interpreter (it imports Yade as a module, opening no port).
/usr/bin/python3 -c "import sys; sys.path.insert(0, '/usr/lib/x86_64-linux-gnu/yade-double/py'); import yade" \
  >/dev/null
echo "demcal installed: $(.venv/bin/python --version), Yade $(dpkg-query -W -f='${Version}' yade)"
