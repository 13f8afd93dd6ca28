"""The command line against the API (in-process transport), from CSV files to downloaded results."""

from dataclasses import replace
from pathlib import Path

import httpx
import pytest

from demcal.cli.__main__ import main, progress_line
from demcal.optimizers import OPTIMIZERS
from demcal.worker.synthetic import write_curves_csv
from tests.fakes import FakeSimulator
from tests.worker.test_runner import run_next


@pytest.fixture
def cli(client, monkeypatch, api_keys):
    # The TestClient speaks httpx's API over the ASGI app: the CLI's requests reach the real routes.
    monkeypatch.setattr(httpx, "Client", lambda base_url, timeout, headers: client)
    monkeypatch.setenv("DEMCAL_API_KEY", api_keys["lab-a"])
    return main


def test_submit_watch_and_download_results(cli, client, sessions, valid_request, tmp_path, capsys):
    for test in valid_request["tests"]:
        write_curves_csv(tmp_path / f"lab_{test['confining_pressure_mpa']:g}MPa.csv", test)
    cli(["submit", str(tmp_path / "lab_1MPa.csv"), str(tmp_path / "lab_5MPa.csv"), "--free", "em:5:120:38.9",
         "--free", "phi_b:10:50", "--fixed", "c=40", "--preset", "tiny", "--max-evaluations", "4",
         "--replicates", "2", "--method", "tpe"])
    submitted = capsys.readouterr().out
    assert "calibration 1 queued" in submitted
    # 4 TPE evaluations of 2 σ3 on 2 packings, one point at a time.
    assert "estimated cost: about" in submitted and "in 16 simulations" in submitted
    run_next(sessions, FakeSimulator())
    assert "trial" in client.get("/calibrations/1/evaluations").json()["items"][0]["optimizer_fields"]  # TPE ran
    cli(["watch", "1"])
    assert "#1 succeeded [" + "#" * 30 + "], 4/4 evaluations, best R2" in capsys.readouterr().out
    cli(["results", "1", "--out", str(tmp_path / "report")])
    files = sorted(p.name for p in (tmp_path / "report").iterdir())
    assert files == sorted(["calibration.json", "evaluations.csv", "accepted.csv", "best_curves.csv", "intervals.csv",
                            "r2_history.png", "r2_history.svg", "curves.png", "curves.svg",
                            "parameter_pairs.png", "parameter_pairs.svg"])
    printed = capsys.readouterr().out
    assert "em_gpa = " in printed and " GPa, interval " in printed and "% of its bounds" in printed
    assert "95 % credible intervals of the surrogate posterior" in printed and "em_gpa: posterior median" in printed
    assert "inside their 95 % predictive band" in printed


def test_headerless_files_of_sigma_d_alone_are_submitted_with_their_drops_printed(cli, capsys):
    granite = Path(__file__).resolve().parent.parent / "docs" / "examples" / "lac_du_bonnet_granite"
    cli(["submit", str(granite / "p_4.txt"), str(granite / "p_20.txt"), "--columns",
         "axial_strain[%],axial_stress[MPa]", "--sigma3", "4,20", "--free", "em:40:250", "--preset", "tiny"])
    printed = capsys.readouterr().out.splitlines()
    assert printed[0].startswith("calibration 1 queued") and printed[1].startswith("estimated cost: about")
    assert [line.split(" (")[0] for line in printed[2:]] == [
        "warning: p_4.txt: dropped 16 points after the peak", "warning: p_20.txt: dropped 1 point at the start",
        "warning: p_20.txt: dropped 30 points after the peak"]


def test_bad_input_is_reported_by_field(cli, tmp_path, valid_request):
    write_curves_csv(tmp_path / "lab_5MPa.csv", valid_request["tests"][1])
    with pytest.raises(SystemExit) as exit_info:
        cli(["submit", str(tmp_path / "lab_5MPa.csv"), "--free", "em:120:5"])
    assert "must be below upper" in str(exit_info.value)


def test_noise_floor_reruns_the_best_point_nudged(cli, client, sessions, valid_request, tmp_path, capsys,
                                                   monkeypatch):
    write_curves_csv(tmp_path / "lab_5MPa.csv", valid_request["tests"][1])
    cli(["submit", str(tmp_path / "lab_5MPa.csv"), "--free", "em:5:120:38.9", "--preset", "tiny",
         "--max-evaluations", "3"])
    run_next(sessions, FakeSimulator())
    capsys.readouterr()
    simulator = FakeSimulator()
    # The command polls with time.sleep; the worker runs the job in that pause.
    monkeypatch.setattr("demcal.cli.__main__.time.sleep", lambda seconds: run_next(sessions, simulator))
    cli(["noise-floor", "1", "--repeats", "2", "--wait"])
    output = capsys.readouterr().out
    assert "sensitivity 2 queued" in output and "succeeded: R2 at the best point" in output
    best = client.get("/calibrations/1/best").json()
    assert simulator.calls[0] == best["microparameters"]
    assert simulator.calls[2] == {name: value * (1 + 2e-6) for name, value in best["microparameters"].items()}
    job = client.get("/sensitivities/2").json()
    assert job["base_r2"] == best["r2"]
    assert job["determinism"]["repeat_nudge_relative"] == 1e-6 and job["determinism"]["runs"] == 3
    assert job["job"]["sample"]["preset"] == "tiny"


def test_synthetic_curves_written_as_csv_read_back_as_the_api_reads_lab_files(tmp_path, valid_request):
    from demcal.worker.synthetic import read_curves_csv

    test = valid_request["tests"][1]
    write_curves_csv(tmp_path / "lab_5MPa.csv", test)
    assert read_curves_csv(tmp_path / "lab_5MPa.csv", 5.0) == test


def test_the_methods_offered_are_the_registrys(monkeypatch, capsys):
    # A method registered in demcal.optimizers is a choice, with its summary in the help; the CLI lists none itself.
    monkeypatch.setitem(OPTIMIZERS, "random", replace(OPTIMIZERS["tpe"], summary="uniform draws"))
    monkeypatch.setenv("COLUMNS", "400")  # the help on one line
    with pytest.raises(SystemExit):
        main(["submit", "lab.csv", "--free", "em:1:2", "--method", "bogus"])
    known = ", ".join(f"'{name}'" for name in OPTIMIZERS)  # "random" included
    assert f"invalid choice: 'bogus' (choose from {known})" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["submit", "--help"])
    assert "random: uniform draws" in capsys.readouterr().out


def test_strengths_and_moduli_alone_are_submitted_and_reported(cli, client, sessions, tmp_path, capsys):
    envelope = tmp_path / "envelope.csv"
    envelope.write_text("sigma3[MPa],sigma1_peak[MPa]\n0,40\n5,70\n\n10,95\n", encoding="utf-8")
    cli(["submit", "--strengths", str(envelope), "--moduli", "0:20:0.2:2-8", "--free", "em:30:70",
         "--preset", "tiny", "--max-evaluations", "3", "--method", "gsa"])
    assert "calibration 1 queued" in capsys.readouterr().out
    stored = client.get("/calibrations/1/export").json()["request"]
    assert [(t["test_type"], t["confining_pressure_mpa"]) for t in stored["value_tests"]] == [
        ("strength", 0.0), ("strength", 5.0), ("strength", 10.0), ("moduli", 0.0)]
    assert stored["value_tests"][3]["stress_range_mpa"] == [2.0, 8.0] and stored["tests"] == []
    run_next(sessions, FakeSimulator())
    cli(["results", "1", "--out", str(tmp_path / "report")])
    printed = capsys.readouterr().out
    assert "strength at σ3 = 10 MPa: peak_deviatoric_stress_mpa lab 85, DEM" in printed
    assert "moduli at σ3 = 0 MPa: youngs_modulus_gpa lab 20, DEM" in printed and "poissons_ratio lab 0.2" in printed
    assert (tmp_path / "report" / "curves.png").stat().st_size > 0


def test_a_strength_file_without_its_columns_is_refused_by_name(cli, tmp_path):
    envelope = tmp_path / "envelope.csv"
    envelope.write_text("pressure,strength\n0,40\n", encoding="utf-8")
    with pytest.raises(SystemExit) as exit_info:
        cli(["submit", "--strengths", str(envelope), "--free", "em:30:70"])
    assert "names no σ3 and peak σ1 column" in str(exit_info.value)


def test_the_watch_line_shows_the_simulations_in_flight():
    calibration = {"id": 3, "status": "running", "evaluations_done": 2, "max_evaluations": 8, "best_r2": 0.25,
                   "estimated_time_left_s": None, "status_reason": None, "simulations_in_flight": [
                       {"test": "σ3 = 10 MPa", "replicate": 0, "elapsed_s": 7200.0, "axial_strain_percent": 0.314,
                        "strain_limit_percent": 0.7},
                       {"test": "brazilian", "replicate": 0, "elapsed_s": 30.0, "axial_strain_percent": None,
                        "strain_limit_percent": None}]}
    assert progress_line(calibration).endswith("running σ3 = 10 MPa at 0.31/0.70 % strain; brazilian")
    assert progress_line({**calibration, "simulations_in_flight": []}).endswith("best R2 0.25")
