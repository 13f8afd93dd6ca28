"""The web page in a real browser: headless Chromium (Debian) driven by Playwright, real API, worker and Yade."""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest

from tests.processes import (
    create_api_key,
    free_port,
    service_environment,
    start,
    wait_until_healthy,
)
from worker.synthetic import write_curves_csv

pytestmark = pytest.mark.yade
ROOT = Path(__file__).resolve().parent.parent
SCREENSHOT = ROOT / "docs" / "calibration_page.png"


def test_upload_submit_watch_see_the_plots_and_measure_the_noise_floor(tmp_path, packing_cache, synthetic_lab_tests):
    assert shutil.which("node") and Path("/usr/bin/chromium").exists(), "scripts/install.sh installs node and chromium"
    assert (ROOT / "node_modules" / "playwright-core").exists(), "scripts/install.sh runs npm ci"
    lab = synthetic_lab_tests[1.0]
    csv_file = tmp_path / "sandstone_1MPa.csv"
    write_curves_csv(csv_file, lab)
    environment = service_environment(tmp_path, packing_cache)
    key = create_api_key(environment, "browser")
    port = free_port()
    api = start("service", environment, tmp_path / "api.log", "--port", str(port))
    worker = start("worker", environment, tmp_path / "worker.log")
    try:
        wait_until_healthy(f"http://127.0.0.1:{port}")
        started = time.monotonic()
        result = subprocess.run(["node", str(ROOT / "tests" / "browser" / "calibration_page.mjs"),
                                 f"http://127.0.0.1:{port}/", key, str(csv_file), str(tmp_path / "page.png")],
                                capture_output=True, text=True, timeout=420, cwd=ROOT)
        print(f"browser test: {time.monotonic() - started:.1f} s")
    finally:
        worker.terminate()
        api.terminate()
        worker.wait(timeout=30)
        api.wait(timeout=30)
    assert result.returncode == 0, result.stdout + result.stderr + (tmp_path / "worker.log").read_text()[-2000:]
    assert (tmp_path / "page.png").stat().st_size > 10_000
    if os.environ.get("DEMCAL_UPDATE_SCREENSHOT"):  # refreshes docs/calibration_page.png
        shutil.copy(tmp_path / "page.png", SCREENSHOT)
