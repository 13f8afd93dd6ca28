"""Each way a Yade run fails, provoked for real, ends as a failure with its reason."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest

from demcal.calibration import unscorable_reason
from demcal.curves import TriaxialCurves
from demcal.parameters import complete_microparameters
from demcal.presets import SAMPLE_PRESETS, LoadingProtocol
from demcal.worker.simulator import YadeSimulator
from devtools.processes import yade_processes_under

pytestmark = pytest.mark.yade
TABLE_3_2 = complete_microparameters({})


def simulator(tmp_path, packing_cache, protocol=LoadingProtocol(), **options):
    return YadeSimulator(SAMPLE_PRESETS["tiny"], protocol, work_dir=tmp_path / "work",
                         packing_cache_dir=packing_cache, **options)


def test_an_exploding_sample_exits_non_zero_with_the_scripts_message(tmp_path, packing_cache):
    (outcome,) = simulator(tmp_path, packing_cache)({**TABLE_3_2, "em_gpa": -1.0}, [5.0])
    assert outcome.curves is None
    assert outcome.failure.startswith("Yade exited with code 3: simulation failed: sample exploded")
    assert "bonds created" in outcome.log_tail


def test_a_simulation_past_its_time_limit_is_killed_with_its_process_group(tmp_path, packing_cache):
    (outcome,) = simulator(tmp_path, packing_cache, timeout_s=1.0)(TABLE_3_2, [5.0])
    assert outcome.curves is None and outcome.failure.startswith("simulation timed out after 1 s")
    assert not yade_processes_under(tmp_path) and not list((tmp_path / "work").iterdir())


def test_a_crashed_yade_is_reported_by_its_signal_and_yade_runs_below_the_apis_priority(tmp_path, packing_cache):
    outcomes = []
    run = threading.Thread(target=lambda: outcomes.extend(simulator(tmp_path, packing_cache)(TABLE_3_2, [5.0])))
    run.start()
    deadline = time.monotonic() + 30
    while not (pids := yade_processes_under(tmp_path)):
        assert time.monotonic() < deadline
        time.sleep(0.05)
    time.sleep(1.0)  # let it get into the simulation
    assert os.getpriority(os.PRIO_PROCESS, pids[0]) == min(os.getpriority(os.PRIO_PROCESS, 0) + 10, 19)
    os.kill(pids[0], signal.SIGSEGV)
    run.join()
    (outcome,) = outcomes
    assert outcome.failure.startswith("Yade was killed by SIGSEGV")


def test_a_curve_too_short_to_score_is_a_failure(tmp_path, packing_cache):
    protocol = LoadingProtocol(max_axial_strain=1e-6, record_every_iterations=200)
    (outcome,) = simulator(tmp_path, packing_cache, protocol)(TABLE_3_2, [5.0])
    assert outcome.failure is None and outcome.diagnostics["stop_reason"] == "strain_limit"
    assert unscorable_reason(outcome.curves).startswith("simulated curve too short to score")


def test_bad_input_is_refused_by_the_script(tmp_path, packing_cache):
    (outcome,) = simulator(tmp_path, packing_cache)(TABLE_3_2, [-1.0])
    assert outcome.failure.startswith("Yade exited with code 2")
    assert "confining_pressure_pa must be >= 0 (0 is unconfined compression)" in outcome.failure


def test_nan_in_a_simulated_curve_makes_it_unscorable():
    strain = [0.001 * i for i in range(20)]
    curves = TriaxialCurves.from_lists(strain, [1.0] * 19 + [float("nan")], [0.0] * 20)
    assert unscorable_reason(curves) == "simulated deviatoric_stress_mpa contains NaN or infinite values"
