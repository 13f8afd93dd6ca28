"""The web page in a real browser: headless Chromium (Debian's) driven by Python's Playwright, real API, worker and
Yade."""

from __future__ import annotations

import os
import re
import shutil
import time
from pathlib import Path

import pytest

from demcal.worker.synthetic import write_curves_csv
from devtools.processes import (
    create_api_key,
    free_port,
    service_environment,
    start,
    wait_until_healthy,
)
from tests.samples import PIPELINE_SAMPLE_REQUEST

pytestmark = pytest.mark.yade
ROOT = Path(__file__).resolve().parent.parent
SCREENSHOT = ROOT / "docs" / "calibration_page.png"


CHROMIUM = os.environ.get("CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]


def drive_the_page(url: str, api_key: str, csv_file: Path, screenshot: Path) -> str:
    """Upload a CSV and a Brazilian strength, see the curves, submit, watch a calibration of a custom sample on two
    packings finish live, check the plots, the test terms and the intervals, measure the noise floor, save a screenshot.
    Returns the final status line."""
    from playwright.sync_api import sync_playwright

    errors: list[str] = []
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1100})
            page.on("pageerror", lambda error: errors.append(str(error)))
            page.goto(url)
            page.fill("#api-key", api_key)
            page.dispatch_event("#api-key", "change")
            page.wait_for_selector("#calibrations")

            page.click("#nav-new")
            page.wait_for_selector("#parameters input[name=free-em_gpa]")
            page.set_input_files("#csv-files", str(csv_file))
            page.wait_for_selector("#preview-stress svg path")
            assert page.input_value(".sigma3") == "1", "σ3 read from the file name"
            page.uncheck("input[name=free-t_mpa]")
            page.fill("input[name=max_evaluations]", "3")
            page.select_option("select[name=preset]", "custom")
            for name, size in PIPELINE_SAMPLE_REQUEST.items():
                page.fill(f"input[name={name}]", str(size))
            page.fill("input[name=replicates]", "2")
            page.fill("input[name=brazilian]", "5,8")  # a decimal comma, as a European lab types it
            page.fill("input[name=name]", "browser test")
            # Three evaluations are too few for a surrogate: this page test reads the R2 intervals.
            page.select_option("select[name=uncertainty_method]", "noise likelihood")
            page.click("#submit-button")
            page.wait_for_url(re.compile(r"#/calibrations/\d+$"))

            page.wait_for_selector("body[data-finished=true]", timeout=300_000)
            page.wait_for_selector("#stress-chart svg path")
            status = page.text_content("#status-line")
            assert status.startswith("succeeded"), status
            assert page.locator("#evaluations tbody tr").count() == 3
            assert page.locator("#r2-chart svg path").count() >= 1
            assert page.locator("#stress-chart svg path").count() >= 2
            best = page.text_content("#best")
            assert "E (GPa)" in best and "Brazilian 1: σt lab / DEM (MPa)5.800 / " in best, best
            assert page.locator("#stress-chart svg path.band").count() == 1, "one replicate band"
            page.wait_for_selector("#uncertainty[data-shown=true]")
            assert page.locator("#uncertainty tbody tr").count() == 2, "intervals of em_gpa and phi_b_deg"
            assert page.text_content("#uncertainty-method").startswith("noise likelihood: the expected floor")
            page.wait_for_function("document.querySelector('#pairs').naturalWidth > 0", timeout=30_000)
            page.click("#noise-floor")
            page.wait_for_selector("#noise-floor-result[data-finished=true]", timeout=300_000)
            floor = page.text_content("#noise-floor-result")
            assert re.search(r"succeeded: R2 at the best point .*nudged repeats .*, .*, .*, .*; spread ", floor), floor
            page.screenshot(path=str(screenshot), full_page=True)
        finally:
            browser.close()
    assert not errors, errors
    return status


def test_upload_submit_watch_see_the_plots_and_measure_the_noise_floor(tmp_path, packing_cache, synthetic_lab_tests):
    assert Path(CHROMIUM).exists(), "scripts/install.sh installs Debian's chromium"
    lab = synthetic_lab_tests[1.0]
    csv_file = tmp_path / "sandstone_1MPa.csv"
    write_curves_csv(csv_file, lab)
    environment = service_environment(tmp_path, packing_cache)
    key = create_api_key(environment, "browser")
    port = free_port()
    api = start("demcal.service", environment, tmp_path / "api.log", "--port", str(port))
    worker = start("demcal.worker", environment, tmp_path / "worker.log")
    try:
        wait_until_healthy(f"http://127.0.0.1:{port}")
        started = time.monotonic()
        try:
            drive_the_page(f"http://127.0.0.1:{port}/", key, csv_file, tmp_path / "page.png")
        except AssertionError as error:
            raise AssertionError(f"{error}\n{(tmp_path / 'worker.log').read_text()[-2000:]}") from error
        print(f"browser test: {time.monotonic() - started:.1f} s")
    finally:
        worker.terminate()
        api.terminate()
        worker.wait(timeout=30)
        api.wait(timeout=30)
    assert (tmp_path / "page.png").stat().st_size > 10_000
    if os.environ.get("DEMCAL_UPDATE_SCREENSHOT"):  # refreshes docs/calibration_page.png
        shutil.copy(tmp_path / "page.png", SCREENSHOT)
