"""The Yade Brazilian disc test itself: does the disc split like rock?

The script runs as the worker runs it (`worker.simulator.YadeSimulator`) at
the tiny preset, whose disc is the protocol's smallest, D = 15 mm × T = 7.5 mm
(~290 spheres, a few seconds): the 10 mm disc of the tiny prism's width holds
~75 spheres, 6 across, and with packing seed 1 it fails by crushing under a
single-sphere platen contact, the disc tilting, rather than by splitting
(σt 2.0 MPa, 6 bonds broken, at t = 4.5 MPa).
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from demcal.parameters import complete_microparameters
from demcal.presets import SAMPLE_PRESETS, BrazilianProtocol, LoadingProtocol
from demcal.worker.simulator import BRAZILIAN_SCRIPT, YadeSimulator, brazilian_input

pytestmark = [pytest.mark.yade, pytest.mark.xdist_group("yade_scripts_brazilian")]  # see test_triaxial.py
YADE_PYTHON = "/usr/bin/python3"
SAMPLE = SAMPLE_PRESETS["tiny"]
DISC_DIAMETER_MM = 15.0
BOND_TENSILE_STRENGTHS_MPA = (4.5, 9.0)


def run_script(input_document: dict, run_dir: Path) -> tuple[subprocess.CompletedProcess, Path]:
    run_dir.mkdir(parents=True, exist_ok=True)
    input_path, output_path = run_dir / "input.json", run_dir / "output.json"
    input_path.write_text(json.dumps(input_document))
    environment = {**os.environ, "OMP_NUM_THREADS": "1"}
    for name in ("VIRTUAL_ENV", "PYTHONHOME", "PYTHONPATH"):
        environment.pop(name, None)
    process = subprocess.run([YADE_PYTHON, str(BRAZILIAN_SCRIPT), str(input_path), str(output_path)],
                             capture_output=True, text=True, env=environment, timeout=300)
    return process, output_path


def disc_input(packing_cache: Path, t_mpa: float) -> dict:
    return brazilian_input(complete_microparameters({"t_mpa": t_mpa}), SAMPLE, LoadingProtocol(),
                           BrazilianProtocol(), packing_cache)


@pytest.fixture(scope="module")
def discs(packing_cache):
    """Table 3.2's microparameters with t = 4.5 MPa (its value) and 9 MPa, by t: the output documents."""
    simulator = YadeSimulator(SAMPLE, work_dir=packing_cache / "work", packing_cache_dir=packing_cache)
    results = {}
    for t_mpa in BOND_TENSILE_STRENGTHS_MPA:
        (outcome,) = simulator(complete_microparameters({"t_mpa": t_mpa}), [], simulations=["brazilian"])
        assert outcome.failure is None and outcome.simulation == "brazilian", outcome.log_tail
        results[t_mpa] = {**outcome.curves.to_dict(), "diagnostics": outcome.diagnostics}
    return results


def test_force_peaks_then_drops_sharply(discs):
    for result in discs.values():
        force = np.asarray(result["force_kn"])
        displacement = np.asarray(result["platen_displacement_mm"])
        diagnostics = result["diagnostics"]
        assert diagnostics["stop_reason"] == "post_peak_drop"
        assert displacement[0] == 0.0 and np.all(np.diff(displacement) > 0)
        peak = int(np.argmax(force))
        assert 0 < peak < len(force) - 1
        assert force[peak] * 1e3 == pytest.approx(diagnostics["peak_force_n"])
        assert force[-1] < 0.5 * force[peak]
        assert min(diagnostics["platen_contacts_at_peak"]) >= 2


def test_tensile_strength_is_of_the_bond_strengths_order_and_grows_with_it(discs):
    weak, strong = (discs[t] for t in BOND_TENSILE_STRENGTHS_MPA)
    for t_mpa, result in discs.items():
        d = result["diagnostics"]
        assert 0.5 * t_mpa < result["tensile_strength_mpa"] < 2.5 * t_mpa
        assert result["tensile_strength_mpa"] == pytest.approx(
            2 * d["peak_force_n"] / (np.pi * d["disc_diameter_m"] * d["disc_thickness_m"]) / 1e6)
        assert d["disc_diameter_m"] == pytest.approx(DISC_DIAMETER_MM * 1e-3, rel=1e-2)
        assert d["disc_thickness_m"] == pytest.approx(DISC_DIAMETER_MM * 0.5e-3, rel=1e-2)
    assert strong["tensile_strength_mpa"] > 1.5 * weak["tensile_strength_mpa"]


def test_broken_bonds_concentrate_along_the_loaded_diameter(discs):
    for result in discs.values():
        d = result["diagnostics"]
        assert d["broken_bonds"] == d["bonds_at_loading_start"] - d["bonds_at_end"] > 0.1 * d["bonds_created"]
        baseline = max(d["central_band_area_fraction"], d["central_band_bond_fraction"])
        assert d["broken_bonds_central_fraction"] > baseline + 0.15


def test_bonds_survive_until_loading_and_break_in_failure(discs):
    for result in discs.values():
        d = result["diagnostics"]
        assert d["bonds_created"] > 4 * d["spheres"]  # γint = 1.5 gives a dense bond network
        assert d["bonds_at_loading_start"] >= 0.95 * d["bonds_created"]
        assert d["bonds_at_end"] < d["bonds_created"]
        assert d["time_step_s"] > 0 and d["loading_iterations"] > 0
    assert discs[BOND_TENSILE_STRENGTHS_MPA[1]]["diagnostics"]["packing_cache_hit"]


def test_bad_input_exits_2_without_output(packing_cache, tmp_path):
    document = disc_input(packing_cache, 4.5)
    del document["loading"]["max_diametral_strain"]
    process, output_path = run_script(document, tmp_path)
    assert process.returncode == 2, process.stderr
    assert "max_diametral_strain" in process.stderr
    assert not output_path.exists()
