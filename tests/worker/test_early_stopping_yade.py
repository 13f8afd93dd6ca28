"""Real Yade: the stream of recorded points, a call stopped mid-simulation, and a calibration whose early stops
change nothing but its cost."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from demcal.annealing import AnnealingSettings
from demcal.calibration import CalibrationProblem, calibrate
from demcal.curves import LabTest, TriaxialCurves
from demcal.early_stopping import score_lower_bound
from demcal.objective import score_test
from demcal.optimizer import OptimizerSettings
from demcal.parameters import complete_microparameters
from demcal.worker.simulator import YadeSimulator
from tests.samples import PIPELINE_SAMPLE

pytestmark = pytest.mark.yade
TABLE_3_2 = complete_microparameters({})


@pytest.fixture(scope="module")
def simulator(packing_cache):
    return YadeSimulator(PIPELINE_SAMPLE, work_dir=packing_cache / "work", packing_cache_dir=packing_cache)


def lengths(outcomes):
    return [0 if o.curves is None else len(o.curves.axial_strain) for o in outcomes]


def test_the_stream_is_the_curve_and_a_stopped_call_keeps_what_it_streamed(simulator, synthetic_lab_tests):
    snapshots, in_flight = [], []

    def watch(so_far):
        snapshots.append(so_far)
        in_flight.append(simulator.in_flight())
        return False

    microparameters = complete_microparameters({"em_gpa": 60.0})
    (full,) = simulator(microparameters, [1.0], stop_early=watch)
    assert not full.stopped_early and full.failure is None
    points = len(full.curves.axial_strain)
    # What the job's status shows of a long run: the simulation in flight and its axial strain so far, at every
    # streamed point (the watch's last call comes once the run has ended).
    assert all(len(running) == 1 and running[0].test == "σ3 = 1 MPa" and running[0].replicate == 0
               and running[0].strain_limit_percent == 100 * simulator.protocol.max_axial_strain
               for running in in_flight[:points])
    assert [running[0].axial_strain_percent for running in in_flight[:points]] == \
        pytest.approx(100 * full.curves.axial_strain, rel=1e-12)
    assert simulator.in_flight() == []
    assert [lengths(s)[0] for s in snapshots[:points]] == list(range(1, points + 1))
    streamed = snapshots[points - 1][0].curves
    for name, values in full.curves.to_lists().items():
        assert np.allclose(getattr(streamed, name), values, rtol=1e-12, atol=0)
    assert full.cpu_seconds > 0.5 * full.diagnostics["cpu_seconds"]

    # The lower bound along the real stream never passes the final score. (It stays well below it here: while a
    # curve streams, nothing says it will not go on to the lab's last strain, so the bound's normalisation covers
    # the lab's whole range.)
    lab = TriaxialCurves.from_lists(*(synthetic_lab_tests[1.0][k] for k in
                                      ("axial_strain", "deviatoric_stress_mpa", "volumetric_strain")))
    final = score_test(lab, full.curves, 1.0).r2
    bounds = [score_lower_bound(lab, s[0].curves) for s in snapshots[:points]]
    assert 0 < max(bounds) <= final

    stop_at = points // 4

    def stop(so_far):
        return lengths(so_far)[0] >= stop_at

    running = threading.active_count()
    (part,) = simulator(microparameters, [1.0], stop_early=stop)
    assert part.stopped_early and part.failure is None
    assert stop_at <= len(part.curves.axial_strain) < points
    assert np.allclose(part.curves.axial_strain, full.curves.axial_strain[:len(part.curves.axial_strain)])
    # Less CPU, but not in proportion to the points: Yade's start and the isotropic compression come before the
    # first point (stopped at a quarter of the points, a call took 63 % of the full one's CPU on busy cores).
    assert part.cpu_seconds < full.cpu_seconds
    assert threading.active_count() == running  # no reader or timer left behind
    assert not simulator._running  # Yade itself was reaped


def test_a_calibration_with_early_stopping_has_the_same_search_and_simulates_less(packing_cache, synthetic_lab_tests):
    lab = [LabTest(1.0, TriaxialCurves.from_lists(*(synthetic_lab_tests[1.0][k] for k in
                                                    ("axial_strain", "deviatoric_stress_mpa", "volumetric_strain"))))]
    problem = CalibrationProblem(lab, {"em_gpa": (20.0, 80.0), "t_mpa": (0.5, 2.0)}, {"em_gpa": 30.0, "t_mpa": 1.6})
    runs = {}

    def calibration(early_stopping):
        records, accepted = [], []
        # A cool start (T0 = 0.05) puts the certain rejections within a few evaluations.
        settings = OptimizerSettings(seed=11, max_evaluations=10, target_r2=0.0, early_stopping=early_stopping,
                                     method_settings=AnnealingSettings(initial_temperature=0.05))
        result = calibrate(problem, YadeSimulator(PIPELINE_SAMPLE, work_dir=packing_cache / "work",
                                                  packing_cache_dir=packing_cache, max_parallel=1),
                           settings, records.append, accepted.append)
        runs[early_stopping] = records, accepted, result

    threads = [threading.Thread(target=calibration, args=(flag,)) for flag in (False, True)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    (full, accepted_full, result_full), (stopped, accepted_stopped, result_stopped) = runs[False], runs[True]
    assert len(full) == len(stopped) == 10
    assert [r.parameters for r in stopped] == [r.parameters for r in full]
    assert accepted_stopped == accepted_full and result_stopped == result_full
    early = [(s, f) for s, f in zip(stopped, full, strict=True) if s.stopped_early]
    assert early, "no evaluation was stopped: the test proves nothing"
    for s, f in early:
        assert s.r2_lower_bound <= f.r2
        # Fewer points simulated, not less CPU per pair: on two shared cores one run's CPU varies by ±20 % (a run
        # stopped at 90 % of its points once took 12.5 s against its full twin's 10.8 s). The CPU saved is the
        # benchmark's figure (bench/early_stopping.py), over hundreds of evaluations.
        (stopped_outcome,), (full_outcome,) = s.outcomes, f.outcomes
        assert stopped_outcome.stopped_early
        assert len(stopped_outcome.curves.axial_strain) < len(full_outcome.curves.axial_strain)
