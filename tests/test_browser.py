"""The web page in a real browser: headless Chromium (Debian's) driven by Python's Playwright, once against the real
API, worker and Yade, once against fixed API answers (a surrogate posterior, warnings of every kind) served under
the service's own security headers."""

from __future__ import annotations

import itertools
import json
import math
import os
import re
import shutil
import time
from pathlib import Path

import numpy as np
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
            page.wait_for_selector("#preview-stress canvas")
            check_chart(page, "#preview-stress")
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
            page.wait_for_selector("#pairs-placeholder")
            assert page.locator("#pairs").count() == 0, "a placeholder, not a broken image, while it runs"

            page.wait_for_selector("body[data-finished=true]", timeout=300_000)
            page.wait_for_selector("#stress-chart canvas")
            status = page.text_content("#status-line")
            assert status.startswith("succeeded"), status
            assert page.locator("#evaluations tbody tr").count() == 3
            assert check_chart(page, "#r2-chart")["log_y"]
            stress = check_chart(page, "#stress-chart")
            check_chart(page, "#volume-chart")
            dashes = {s["label"]: s["dash"] for s in stress["series"] if "range of" not in s["label"]}
            assert dashes.keys() == {"σ3 1 MPa lab", "σ3 1 MPa DEM mean of 2"}, dashes
            assert dashes["σ3 1 MPa lab"] is None and dashes["σ3 1 MPa DEM mean of 2"], "lab solid, DEM dashed"
            assert stress["bands"] == 1, "one replicate band"
            best = page.text_content("#best")
            assert "E (GPa)" in best and "Brazilian 1: σt lab / DEM (MPa)5.800 / " in best, best
            page.wait_for_selector("#uncertainty[data-shown=true]")
            assert page.locator("#uncertainty tbody tr").count() == 2, "intervals of em_gpa and phi_b_deg"
            assert page.text_content("#uncertainty-method").startswith("noise likelihood: the expected floor")
            # Predicates as functions: Playwright polls an expression through eval, which the page's CSP refuses.
            page.wait_for_function("() => document.querySelector('#pairs')?.naturalWidth > 0", timeout=30_000)
            check_grouped_warnings(page, status)
            page.click("#noise-floor")
            page.wait_for_selector("#noise-floor-result[data-finished=true]", timeout=300_000)
            floor = page.text_content("#noise-floor-result")
            assert re.search(r"succeeded: R2 at the best point .*nudged repeats .*, .*, .*, .*; spread ", floor), floor
            page.screenshot(path=str(screenshot), full_page=True)
        finally:
            browser.close()
    assert not errors, errors
    return status


def js_fmt(value: float) -> str:
    """A number as the page's fmt writes it (toPrecision(4)), for values between 1e-3 and 1e4."""
    return f"{value:#.4g}"


def check_prediction(page, posted: dict[str, list]) -> None:
    """A finished calibration with a posterior offers the prediction: one lab file read as a submission's, its σ3
    given, posted to /calibrations/7/predictions, followed until its job has finished, the lab's peak judged."""
    assert page.locator("#prediction").is_visible()
    assert page.get_attribute("#prediction-submit", "disabled") is not None, "nothing to predict before a file"
    page.set_input_files("#prediction-file", files=[{"name": "unseen.csv", "mimeType": "text/csv",
                                                     "buffer": UNSEEN_CSV.encode()}])
    page.wait_for_function("() => !document.querySelector('#prediction-submit').disabled")
    lab_peak = js_fmt(max(unseen_test()["deviatoric_stress_mpa"]))
    read = page.text_content("#prediction-file-read")
    assert read.startswith(f"unseen.csv: 1 test(s), 40 points, peak σd {lab_peak} MPa"), read
    page.fill("#prediction-sigma3", "10")
    page.fill("#prediction-draws", "4")
    page.click("#prediction-submit")
    page.wait_for_selector("#prediction-status[data-finished=true]", timeout=15_000)
    [request] = posted["prediction request"]
    assert request["draws"] == 4 and len(request["tests"]) == 1, request
    sent, read = request["tests"][0], unseen_test()
    assert sent["confining_pressure_mpa"] == 10.0
    assert sent["axial_strain"] == read["axial_strain"] and sent["volumetric_strain"] == read["volumetric_strain"]
    assert len(posted["prediction looks"]) == 2, "followed until its job had finished"
    assert page.text_content("#prediction-status") == "prediction 31 succeeded: 4 of 4 draws simulated"
    cells = page.locator("#prediction-result tbody tr").first.locator("td").all_text_contents()
    assert cells[:5] == ["σ3 10 MPa", lab_peak, "61.88 ± 1.750", "60.00 – 64.00 (4 draws)",
                         "inside the 95 % band 50.00 – 74.00"], cells


def check_comparison(page, calibrations: dict[int, dict]) -> None:
    """Two calibrations of the same lab tests at two presets, chosen from the list and by the URL: their settings,
    their parameters' intervals, their macro properties and their curves side by side."""
    page.goto("http://demcal.test/#/")
    page.wait_for_selector("#calibrations input.compare")
    assert page.is_disabled("#compare-button")
    page.check("#calibrations input.compare[value='9']")
    assert page.is_disabled("#compare-button"), "one calibration is no comparison"
    page.check("#calibrations input.compare[value='7']")
    page.click("#compare-button")
    page.wait_for_url("http://demcal.test/#/compare/9,7")
    page.wait_for_selector("#compare-curves[data-drawn=true]")
    rows = page.locator("#compare-parameters tbody tr")
    assert rows.count() == 2 and rows.nth(0).get_attribute("data-parameter") == "em_gpa"
    for row, name in zip(rows.all(), ("em_gpa", "phi_b_deg"), strict=True):
        cells = row.locator("td").all_text_contents()
        assert cells[0].startswith(name) and len(cells) == 1 + 3 * 2 + 1, cells
        for k, calibration_id in enumerate((9, 7)):
            uncertainty = calibrations[calibration_id]["summary"]["uncertainty"]
            interval, credible = uncertainty["intervals"][name], uncertainty["posterior"]["intervals"][name]
            best = calibrations[calibration_id]["best"]["parameters"][name]
            assert cells[1 + 3 * k: 4 + 3 * k] == [
                js_fmt(best), f"{js_fmt(interval['lower'])} – {js_fmt(interval['upper'])}",
                f"{js_fmt(credible['50']['lower'])} – {js_fmt(credible['50']['upper'])} / "
                f"{js_fmt(credible['90']['lower'])} – {js_fmt(credible['90']['upper'])}"], (calibration_id, cells)
    settings = {r.locator("td").first.text_content(): r.locator("td").all_text_contents()[1:]
                for r in page.locator("#compare-settings tbody tr").all()}
    assert settings["sample"][0].startswith("small (") and settings["sample"][1].startswith("tiny ("), settings
    assert settings["lab curves"] == ["as given", "the same as #9's"], settings
    macro = {r.locator("td").first.text_content(): r.locator("td").all_text_contents()[1:]
             for r in page.locator("#compare-macro tbody tr").all()}
    assert {"E (GPa)", "ν", "peak σd in UCS (MPa)", "peak σd at σ3 5 MPa (MPa)"} <= macro.keys(), macro
    assert "σt, Brazilian (MPa)" not in macro, "no row of what neither calibration has"
    peaks = []
    for calibration_id in (9, 7):
        properties = calibrations[calibration_id]["best"]["macro_properties"]
        lab, dem = (properties[side]["tests"][0]["peak_deviatoric_stress_mpa"]
                    for side in ("experimental", "simulated"))
        peaks.append(f"{js_fmt(lab)} / {js_fmt(dem)} ({'+' if dem > lab else ''}{100 * (dem - lab) / lab:.1f} %)")
    assert macro["peak σd in UCS (MPa)"] == peaks and peaks[0] != peaks[1], (macro, peaks)
    charts = {}
    for calibration_id in (9, 7):
        for kind in ("stress", "volume"):
            charts[calibration_id, kind] = check_chart(
                page, f"#compare-curves [data-calibration='{calibration_id}'] .{kind}")
    scales = {key: page.eval_on_selector(f"#compare-curves [data-calibration='{key[0]}'] .{key[1]}",
                                         "e => ['x', 'y'].map(s => [e.chart.scales[s].min, e.chart.scales[s].max])")
              for key in charts}
    for kind in ("stress", "volume"):
        assert scales[9, kind] == scales[7, kind], ("side by side on the same axes", scales)
    highest = max(calibrations[9]["best"]["tests"][1]["replicates"][1]["deviatoric_stress_mpa"])
    assert scales[7, "stress"][1][1] >= highest, "calibration 7's chart reaches up to 9's highest curve"
    assert charts[9, "stress"]["legend_labels"][:2] == ["UCS lab", "UCS DEM"]
    # The same view from its address alone.
    page.goto("http://demcal.test/#/")
    page.wait_for_selector("#calibrations input.compare")
    page.goto("http://demcal.test/#/compare/7,9")
    page.wait_for_selector("#compare-curves[data-drawn=true]")
    assert page.locator("#compare-curves > div").evaluate_all("columns => columns.map(c => c.dataset.calibration)") \
        == ["7", "9"]
    assert page.locator("#compare-parameters tbody tr").count() == 2


def check_grouped_warnings(page, status: str) -> None:
    """Every warning the API gives (the request's, the intervals') is in one <details> group whose summary counts
    it, none of them in the status line."""
    warnings = page.evaluate("async () => { const c = await api(location.hash.slice(1)); "
                             "return [...c.warnings, ...(c.uncertainty ? c.uncertainty.warnings : [])] }")
    listed = page.locator("#warnings li").all_text_contents()
    assert len(listed) == len(warnings) and all(any(w.endswith(text) for w in warnings) for text in listed), \
        (warnings, listed)
    for group in page.locator("#warnings details").all():
        count = re.search(r"\((\d+)\)$", group.locator("summary").text_content()).group(1)
        assert group.locator("li").count() == int(count)
    assert not any(w in status for w in warnings), status
    if not warnings:
        assert page.text_content("#warnings") == "No warnings."


@pytest.mark.yade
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


# ---------------------------------------------------------------- the charts against a served API of fixed answers

CHART_REPORT = """element => {
  const u = element.chart;
  const box = r => [r.left, r.top, r.right, r.bottom];
  const canvas = u.root.querySelector('canvas');
  const rows = [...u.root.querySelectorAll('.u-legend .u-series')].filter(row => row.offsetParent !== null);
  return {
    canvas: [canvas.width, canvas.height],
    plot: box(u.over.getBoundingClientRect()),
    legend: rows.map(row => box(row.getBoundingClientRect())),
    legend_labels: rows.map(row => row.textContent.trim()),
    ticks: JSON.parse(u.root.dataset.ticks),
    log_y: u.scales.y.distr === 3,
    series: u.series.slice(1).map((s, i) => ({label: s.label, dash: s.dash || null, stroke: s.stroke(u, i + 1)})),
    bands: (u.bands || []).length,
  };
}"""


def round_step(step: float) -> bool:
    """1, 2 or 5 × 10^k."""
    mantissa = step / 10 ** math.floor(math.log10(step) + 1e-9)
    return any(math.isclose(mantissa, m, rel_tol=1e-6) for m in (1, 2, 5))


def assert_round_ticks(labels: list[str], log: bool = False) -> None:
    """Linear: equally spaced ticks, a step of 1, 2 or 5 × 10^k, each tick a whole multiple of it. Log: every labelled
    tick is 1, 2 or 5 × 10^k."""
    values = [float(label) for label in labels]
    assert len(values) >= 2, labels
    if log:
        assert all(v > 0 and round_step(v) for v in values), labels
        return
    steps = [b - a for a, b in itertools.pairwise(values)]
    assert all(math.isclose(s, steps[0], rel_tol=1e-6) for s in steps) and round_step(steps[0]), labels
    assert all(abs(v / steps[0] - round(v / steps[0])) < 1e-6 for v in values), labels


def overlaps(a: list[float], b: list[float]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def check_chart(page, selector: str, legend: bool = True) -> dict:
    """The chart drew a canvas, its ticks are round, its legend (if it has one) is outside the plotting area."""
    report = page.eval_on_selector(selector, CHART_REPORT)
    assert min(report["canvas"]) > 0, report["canvas"]
    assert set(report["ticks"]) == {"0", "1"}, report["ticks"]
    assert_round_ticks(report["ticks"]["0"])
    assert_round_ticks(report["ticks"]["1"], log=report["log_y"])
    assert bool(report["legend"]) == legend, report["legend_labels"]
    for row in report["legend"]:
        assert not overlaps(row, report["plot"]), (selector, row, report["plot"])
    return report


def fixed_calibration(running: bool, calibration_id: int = 7, preset: str = "tiny", centre=(31.0, 22.0),
                      name: str = "fixed") -> dict:
    """What the API answers for a calibration of two tests (a UCS test and σ3 = 5 MPa on two packings), through
    its own schemas; the finished one has a surrogate posterior centred on `centre`."""
    from demcal.curves import LabTest, TriaxialCurves
    from demcal.posterior import CredibleInterval, FeatureBand, Posterior
    from demcal.service.schemas import BestOut, EvaluationOut, JobSummary
    from demcal.service.schemas.sample import SampleIn
    from demcal.service.views import macro_comparison, resolution

    names = ("em_gpa", "phi_b_deg")
    rng = np.random.default_rng(3)
    samples = rng.multivariate_normal(centre, [[4.0, 1.5], [1.5, 2.0]], size=400)
    best_point = {"em_gpa": centre[0] + 4, "phi_b_deg": centre[1] - 1}
    posterior = Posterior(
        names=names, samples=samples,
        mean={n: float(v) for n, v in zip(names, samples.mean(0), strict=True)},
        median={n: float(v) for n, v in zip(names, np.median(samples, 0), strict=True)},
        std={n: float(v) for n, v in zip(names, samples.std(0), strict=True)},
        intervals={n: {str(level): CredibleInterval(float(np.quantile(samples[:, k], (1 - level / 100) / 2)),
                                                    float(np.quantile(samples[:, k], (1 + level / 100) / 2)), 0.2)
                       for level in (50, 90, 95)}
                   for k, n in enumerate(names)},
        correlation=np.corrcoef(samples.T), effective_sample_size=350.0, birge_ratio=1.0,
        maximum=(centre[0] + 0.2, centre[1] + 0.1),
        bands=[FeatureBand("σ3 = 5 MPa: peak_deviatoric_stress_mpa", 61.0, 60.0, 55.0, 66.0),
               FeatureBand("σ3 = 5 MPa: axial_strain_at_peak_percent", 0.62, 0.6, 0.52, 0.7),
               FeatureBand("σ3 = 5 MPa: volumetric_strain_at_peak_percent", 0.1, 0.08, 0.02, 0.14)],
        trade_offs=["em_gpa and phi_b_deg trade off (posterior correlation +0.53): the lab tests pin a combination"])
    strain = np.linspace(0.0, 0.009, 60)

    def curves(peak: float, at: float) -> dict:
        stress = peak * (strain / at) * np.exp(1 - strain / at)
        return {"axial_strain": strain.tolist(), "deviatoric_stress_mpa": stress.tolist(),
                "volumetric_strain": (0.4 * strain - 0.3 * strain ** 2 / at).tolist()}

    def result(sigma3: float) -> dict:
        return {"test_type": "ucs" if sigma3 == 0 else "triaxial", "confining_pressure_mpa": sigma3, "r2": 0.01,
                "r2_deviatoric_stress": 0.01, "r2_volumetric_strain": 0.01, "status": "succeeded",
                "failure_reason": None, "duration_s": 2.0, "diagnostics": {}, "log_tail": ""}

    evaluations = [EvaluationOut.model_validate({
        "index": i, "run": 0, "run_index": i, "optimizer_fields": {}, "parameters": {"em_gpa": 30 + i, "phi_b_deg": 21},
        "microparameters": {}, "r2": r2, "status": "succeeded", "failure_reason": None, "duration_s": 2.0,
        "created_at": "2025-01-01T00:00:00Z", "tests": [result(0.0), result(5.0)]}).model_dump(mode="json")
        for i, r2 in enumerate([0.031, 0.012, 0.0184, 0.0062, 0.0071, 0.0049])]
    uncertainty = {
        "method": "surrogate posterior", "floor_multiple": 2.0, "replicates": 2, "model_noise": 0.002,
        "lab_noise": None, "expected_floor": 0.002, "best_r2": 0.0049, "threshold": None, "indistinguishable": [],
        "intervals": {n: {"best": posterior.maximum[k], "lower": posterior.intervals[n]["95"].lower,
                          "upper": posterior.intervals[n]["95"].upper, "share_of_bounds": 0.2}
                      for k, n in enumerate(names)},
        "warnings": [*posterior.trade_offs, "phi_b_deg: the 95 % credible interval spans 41 % of its bounds",
                     "the posterior rests on 350 effective draws"],
        "reason": None, "posterior": posterior.to_dict()}
    summary = JobSummary.model_validate({
        "id": calibration_id, "kind": "calibration", "name": name, "status": "running" if running else "succeeded",
        "status_reason": None, "sample": SampleIn(preset=preset, replicates=2).resolved(),
        "free_parameters": list(names),
        "warnings": ["tests[1] (σ3 = 5 MPa): the curve starts at 4 % of its peak",
                     "tests[1] (σ3 = 5 MPa): axial strain reaches 0.9 %", "sample: height/width = 2.6"],
        "confining_pressures_mpa": [0.0, 5.0], "evaluations_done": 6, "failed_evaluations": 0,
        "stopped_early_evaluations": 0, "simulation_cpu_seconds": 60.0, "max_evaluations": 6, "best_r2": 0.0049,
        "best_parameters": best_point, "best_evaluation_index": 5,
        "created_at": "2025-01-01T00:00:00Z", "started_at": None, "finished_at": None, "elapsed_s": None,
        "evaluations_per_hour": None, "estimated_time_left_s": None, "runs": [], "parameter_statistics": {},
        "uncertainty": None if running else uncertainty}).model_dump(mode="json")
    lab = [curves(40.0, 0.004), curves(61.0, 0.0062)]
    # The DEM's peaks follow E, so that two calibrations' curves differ.
    simulated = [curves(centre[0] + 7, 0.0042), curves(centre[0] + 28, 0.006)]

    def lab_tests(tests: list[dict]) -> list:
        return [LabTest(sigma3, TriaxialCurves.from_lists(**test))
                for sigma3, test in zip((0.0, 5.0), tests, strict=True)]

    best = BestOut.model_validate({
        "calibration_id": calibration_id, "evaluation_index": 5, "r2": 0.0049, "parameters": best_point,
        "microparameters": {**best_point, "t_mpa": 30.0},
        "tests": [{"test_type": "ucs", "confining_pressure_mpa": 0.0, "r2": 0.004, "experimental": lab[0],
                   "simulated": simulated[0], "diagnostics": {}},
                  {"test_type": "triaxial", "confining_pressure_mpa": 5.0, "r2": 0.006, "experimental": lab[1],
                   "simulated": simulated[1], "replicates": [curves(centre[0] + 26, 0.0058),
                                                             curves(centre[0] + 31, 0.0061)],
                   "diagnostics": {}}],
        "macro_properties": macro_comparison(lab_tests(lab), lab_tests(simulated)).model_dump(mode="json"),
        "resolution": resolution(SampleIn(preset=preset, replicates=2).resolved()).model_dump(mode="json"),
        "uncertainty": summary["uncertainty"]}).model_dump(mode="json")
    events = "retry: 600000\n\n" + "".join(f"id: {e['index']}\nevent: evaluation\ndata: {json.dumps(e)}\n\n"
                                           for e in evaluations)
    events += f"event: progress\ndata: {json.dumps(summary)}\n\n" + ("" if running else "event: end\ndata: {}\n\n")
    return {"summary": summary, "best": best, "events": events}


UNSEEN_CSV = "axial_strain,deviatoric_stress_mpa,volumetric_strain\n"  # the file's bytes: the fake reader ignores them


def unseen_test(peak: float = 72.0) -> dict:
    """The unseen lab test of the prediction, as POST /lab-files/preview reads it: σ3 not given by the file."""
    strain = np.linspace(0.0, 0.009, 40)
    stress = peak * (strain / 0.007) * np.exp(1 - strain / 0.007)
    return {"confining_pressure_mpa": None, "axial_strain": strain.tolist(), "deviatoric_stress_mpa": stress.tolist(),
            "volumetric_strain": (0.4 * strain - 0.3 * strain ** 2 / 0.007).tolist()}


def fixed_prediction(summary: dict, request: dict, finished: bool) -> dict:
    """GET /sensitivities/{id} of a prediction job (through SensitivityOut) whose draws' peaks all stay below the
    lab's: the lab's peak is outside their range."""
    from demcal.service.schemas import SensitivityOut

    peaks = [60.0, 62.5, 64.0, 61.0] if finished else [60.0]
    tests = [{"confining_pressure_mpa": t["confining_pressure_mpa"],
              "lab_peak_deviatoric_stress_mpa": max(t["deviatoric_stress_mpa"]), "simulated_peaks_mpa": peaks,
              "mean_mpa": float(np.mean(peaks)), "sd_mpa": float(np.std(peaks, ddof=1)) if len(peaks) > 1 else None,
              "lab_within_range": min(peaks) <= max(t["deviatoric_stress_mpa"]) <= max(peaks) if len(peaks) > 1
              else None, "r2": [0.03, 0.02, 0.025, 0.04][:len(peaks)],
              # A band wide enough for the lab's peak: a specimen's scatter that the draws' range lacks.
              "band_mpa": [50.0, 74.0] if finished else None,
              "lab_within_band": (50.0 <= max(t["deviatoric_stress_mpa"]) <= 74.0) if finished else None}
             for t in request["tests"]]
    job = {**summary, "id": 31, "kind": "sensitivity", "name": "prediction by calibration 7", "free_parameters": [],
           "status": "succeeded" if finished else "running", "uncertainty": None, "warnings": []}
    return SensitivityOut.model_validate({
        "job": job, "base_microparameters": {"em_gpa": 35.0}, "base_r2": 0.01, "table": [],
        "determinism": {"runs": 1, "repeat_nudge_relative": 0.0, "r2_values": [0.01], "spread": None,
                        "standard_deviation": None, "deterministic": None},
        "prediction": {"draws": request["draws"], "done": len(peaks), "failed": 0, "tests": tests},
    }).model_dump(mode="json")


def serve_fixed_api(route, calibrations: dict[int, dict], posted: dict[str, list]) -> None:
    """The page's own files with the service's security headers, and the API's answers for the fixed calibrations:
    their list, a submission (answered as calibration 8 with its cost), a lab file's preview, and a prediction by
    calibration 7 (its request checked by the API's schema) whose job is running at its first look and finished at
    the next. What was posted is kept in `posted`, by route."""
    from demcal.cost import calibration_cost
    from demcal.parameters import MICROPARAMETERS
    from demcal.service.main import SECURITY_HEADERS, STATIC_DIR
    from demcal.service.schemas import CostEstimateOut, JobCreated, JobPage, LabFilePreview, PredictionRequest
    from demcal.service.schemas.sample import SampleIn
    from demcal.statuses import FINISHED_JOB_STATUSES

    path = re.sub(r"^https?://[^/]+", "", route.request.url).split("?")[0]
    method = route.request.method
    calibration = re.match(r"^/calibrations/(\d+)/?(.*)$", path)
    if method == "POST":
        posted.setdefault(path, []).append(route.request.post_data_buffer)
    if path == "/" or path.startswith("/ui/"):
        file = STATIC_DIR / ("index.html" if path == "/" else path.removeprefix("/ui/"))
        types = {".html": "text/html", ".js": "text/javascript", ".css": "text/css"}
        route.fulfill(status=200, headers={**SECURITY_HEADERS, "content-type": types[file.suffix]},
                      body=file.read_bytes())
    elif path == "/parameters":
        route.fulfill(json={"parameters": [{"name": p.name, "symbol": p.symbol, "description": p.description,
                                            "unit": p.unit, "default": p.default, "thesis_bounds": p.thesis_bounds}
                                           for p in MICROPARAMETERS.values()],
                            "job_statuses": {"finished": sorted(FINISHED_JOB_STATUSES)}, "optimizer_methods": {}})
    elif path == "/calibrations" and method == "GET":
        route.fulfill(json=JobPage(items=[calibrations[i]["summary"] for i in sorted(calibrations, reverse=True)],
                                   total=len(calibrations), page=1, page_size=100).model_dump(mode="json"))
    elif path == "/calibrations" and method == "POST":
        cost = calibration_cost(SampleIn(preset="tiny").geometry(), [0.0, 5.0], False, 2, 6, 1, 4)
        posted["cost summary"] = [cost.sentence()]
        route.fulfill(status=202, json=JobCreated(
            id=8, status="queued", url="/calibrations/8",
            cost_estimate=CostEstimateOut(**vars(cost), summary=cost.sentence())).model_dump(mode="json"))
    elif path == "/lab-files/preview":
        test = unseen_test()
        route.fulfill(json=[LabFilePreview(file="unseen.csv", conversions=["axial strain from % to a fraction"],
                                           metadata={}, tests=[test]).model_dump(mode="json")])
    elif path == "/calibrations/7/predictions":
        request = PredictionRequest.model_validate_json(route.request.post_data_buffer).model_dump(mode="json")
        created = JobCreated(id=31, status="queued", url="/sensitivities/31")
        route.fulfill(status=202, json=created.model_dump(mode="json"))
        posted["prediction request"] = [request]
    elif path == "/sensitivities/31":
        looks = posted.setdefault("prediction looks", [])
        looks.append(path)
        route.fulfill(json=fixed_prediction(calibrations[7]["summary"], posted["prediction request"][0],
                                            finished=len(looks) > 1))
    elif calibration and int(calibration.group(1)) in calibrations:
        answers, rest = calibrations[int(calibration.group(1))], calibration.group(2)
        if rest == "events":
            route.fulfill(status=200, headers={"content-type": "text/event-stream"}, body=answers["events"])
        elif rest == "best":
            route.fulfill(json=answers["best"])
        elif rest == "plots/pairs.svg":
            route.fulfill(status=200, headers={"content-type": "image/svg+xml"},
                          body='<svg xmlns="http://www.w3.org/2000/svg" width="300" height="200"><rect width="300" '
                               'height="200" fill="#ddd"/></svg>')
        else:
            route.fulfill(json=answers["summary"])
    else:
        route.fulfill(status=404, json={"detail": f"not served in this test: {path}"})


@pytest.mark.slow
def test_charts_corner_plot_and_warnings_against_fixed_answers():
    """A submission and the calibrations as the API would serve them: the submission's cost on the new
    calibration's page until it finishes, uPlot charts with round ticks and legends off the plotting area, the
    posterior's corner plot and predictive boxes, grouped warnings, a placeholder for the pair plot, a prediction of
    an unseen lab test, two calibrations side by side, all under the service's Content-Security-Policy."""
    from playwright.sync_api import sync_playwright

    assert Path(CHROMIUM).exists(), "scripts/install.sh installs Debian's chromium"
    calibrations = {7: fixed_calibration(running=False), 8: fixed_calibration(running=True),
                    9: fixed_calibration(running=False, calibration_id=9, preset="small", centre=(40.0, 26.0),
                                         name="at small")}
    posted: dict[str, list] = {}
    problems: list[str] = []
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1100})
            page.on("pageerror", lambda error: problems.append(str(error)))
            page.on("console", lambda message: problems.append(message.text) if message.type == "error" else None)
            page.route("**/*", lambda route: serve_fixed_api(route, calibrations, posted))
            page.add_init_script("document.addEventListener('securitypolicyviolation', event => "
                                 "(window.cspViolations ||= []).push(event.effectiveDirective))")

            # A submission: its cost (POST /calibrations's cost_estimate) heads the new calibration's page.
            page.goto("http://demcal.test/#/new")
            page.wait_for_selector("#parameters input[name=free-em_gpa]")
            page.set_input_files("#csv-files", files=[{"name": "lab.csv", "mimeType": "text/csv",
                                                       "buffer": UNSEEN_CSV.encode()}])
            page.wait_for_selector("#preview-stress canvas")
            page.click("#submit-button")
            page.wait_for_url("http://demcal.test/#/calibrations/8")
            assert b'name="job"' in posted["/calibrations"][0]
            cost = page.locator("#cost-estimate")
            cost.wait_for(timeout=5_000)
            assert posted["cost summary"][0].startswith("about ") and "core-hours in 24 simulations" in \
                posted["cost summary"][0]
            assert cost.text_content() == f"Estimated cost: {posted['cost summary'][0]}"
            page.wait_for_selector("#r2-chart canvas")
            assert page.locator("#prediction").is_hidden(), "no prediction without a posterior"
            assert page.locator("#pairs").count() == 0, "no image before the pair plot exists"
            assert page.text_content("#pairs-placeholder").startswith("The pair plot comes when")
            assert page.locator("#posterior").is_hidden()

            # A cost kept for calibration 7 goes once it is seen finished.
            page.evaluate("sessionStorage.setItem('demcal_cost_7', JSON.stringify({summary: 'about 1 core-hour'}))")
            page.goto("http://demcal.test/#/calibrations/7")
            page.wait_for_selector("body[data-finished=true]")
            page.wait_for_selector("#corner .scatter canvas")
            assert page.locator("#cost-estimate").is_hidden()
            assert page.evaluate("sessionStorage.getItem('demcal_cost_7')") is None

            r2 = check_chart(page, "#r2-chart")
            assert r2["log_y"] and r2["ticks"]["1"] == ["0.005", "0.01", "0.02", "0.05", "0.1"], r2["ticks"]
            stress = check_chart(page, "#stress-chart")
            check_chart(page, "#volume-chart")
            by_label = {s["label"]: s for s in stress["series"]}
            assert by_label["UCS lab"]["dash"] is None and by_label["UCS DEM"]["dash"], "lab solid, DEM dashed"
            assert by_label["σ3 5 MPa DEM mean of 2"]["dash"]
            assert by_label["UCS lab"]["stroke"] == by_label["UCS DEM"]["stroke"] != by_label["σ3 5 MPa lab"]["stroke"]
            assert stress["bands"] == 1, "the σ3 = 5 MPa test's range of 2 packings"
            assert stress["legend_labels"] == ["UCS lab", "UCS DEM", "σ3 5 MPa lab", "σ3 5 MPa range of 2 packings",
                                               "σ3 5 MPa DEM mean of 2"], stress["legend_labels"]
            assert "predictive range" in page.text_content("#stress-chart .chart-note")
            page.wait_for_function("() => document.querySelector('#resolution').textContent.length > 0")
            assert "mm prism of about" in page.text_content("#resolution"), "the resolution beside the answer"

            # The corner plot: a histogram per parameter, a scatter below the diagonal, the correlation above.
            assert page.locator("#corner .histogram canvas").count() == 2
            assert page.locator("#corner .scatter canvas").count() == 1
            assert page.text_content("#corner .correlation").startswith("em_gpa · phi_b_deg: ρ = 0.")
            for cell in ["#corner .histogram >> nth=0", "#corner .histogram >> nth=1"]:
                check_chart(page, cell, legend=False)
            check_chart(page, "#corner .scatter")
            assert page.locator("#predictive tbody tr").count() == 3

            # Grouped warnings: one <details> per source and subject, closed until opened.
            summaries = page.locator("#warnings summary").all_text_contents()
            assert summaries == ["lab data and request: tests[1] (σ3 = 5 MPa) (2)", "lab data and request: sample (1)",
                                 "intervals: general (2)", "intervals: phi_b_deg (1)"], summaries
            assert not page.locator("#warnings li").first.is_visible()
            page.click("#warnings summary >> nth=0")
            assert page.locator("#warnings li").first.is_visible()
            assert "warning" not in page.text_content("#status-line")
            page.wait_for_function("() => document.querySelector('#pairs')?.naturalWidth > 0")

            check_prediction(page, posted)
            check_comparison(page, calibrations)

            # Nothing the page did broke its Content-Security-Policy, which is in force: an inline script is refused.
            assert page.evaluate("window.cspViolations || []") == []
            page.evaluate("document.head.appendChild(document.createElement('script')).textContent = 'window.ran = 1'")
            page.wait_for_function("() => (window.cspViolations || []).length === 1")
            assert page.evaluate("[window.ran, window.cspViolations]") == [None, ["script-src-elem"]]
            problems = [p for p in problems if "Content Security Policy" not in p or "inline script" not in p]
        finally:
            browser.close()
    assert not problems, problems
