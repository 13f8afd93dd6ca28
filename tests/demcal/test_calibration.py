import pytest

from demcal.calibration import (
    FAILED_EVALUATION_R2,
    CalibrationProblem,
    StoredEvaluation,
    calibrate,
)
from demcal.optimizer import OptimizerSettings
from demcal.parameters import complete_microparameters, to_simulator_microparameters
from tests.fakes import FakeSimulator, lab_tests

TRUTH = complete_microparameters({})


def problem(**overrides):
    return CalibrationProblem(
        lab_tests=lab_tests(TRUTH),
        bounds={"em_gpa": (5.0, 120.0), "phi_b_deg": (10.0, 50.0)},
        start={"em_gpa": 38.9, "phi_b_deg": 31.4},
        **overrides,
    )


@pytest.mark.slow  # GSA with the thesis's settings until R2 ≤ 2e-4: about 14 CPU s
def test_recovers_known_parameters_and_reports_every_evaluation_first():
    records, accepted = [], []
    result = calibrate(problem(), FakeSimulator(), OptimizerSettings(target_r2=2e-4),
                       records.append, accepted.append)
    assert result.stop_reason == "converged"
    # R2 ≤ 2e-4 leaves the fake's Em–φb valley a few per cent wide.
    assert result.best_x == pytest.approx((50.0, 18.0), rel=0.08)
    assert [r.index for r in records] == list(range(result.evaluations))
    assert records[0].parameters == {"em_gpa": 38.9, "phi_b_deg": 31.4}
    assert records[0].microparameters["phi_c_deg"] == 31.4  # φc follows φb
    assert all(a.r2 == records[a.evaluation_index].r2 for a in accepted)


def test_failed_simulations_get_the_penalty_and_too_many_in_a_row_end_the_run():
    always_failing = FakeSimulator(lambda m: "Yade exited with code 3")
    records = []
    result = calibrate(problem(max_consecutive_failures=4), always_failing, OptimizerSettings(), records.append)
    assert result.stop_reason == "4 evaluations failed in a row"
    assert len(records) == 4 and all(r.r2 is None and r.failure for r in records)
    assert result.best_r2 == FAILED_EVALUATION_R2  # what the optimizer was told
    assert "σ3 = 1 MPa: Yade exited with code 3" in records[0].failure


def test_replay_resumes_without_simulating_stored_points_and_ends_like_an_uninterrupted_run():
    settings = OptimizerSettings(max_evaluations=40, target_r2=0.0)
    full = []
    uninterrupted = calibrate(problem(), FakeSimulator(), settings, full.append)
    stored = [StoredEvaluation(tuple(r.parameters.values()), r.r2) for r in full[:15]]
    simulator, resumed_records = FakeSimulator(), []
    resumed = calibrate(problem(), simulator, settings, resumed_records.append, replay=stored)
    assert len(simulator.calls) == 25
    assert [r.index for r in resumed_records] == list(range(15, 40))
    assert [r.r2 for r in resumed_records] == [r.r2 for r in full[15:]]
    assert resumed == uninterrupted


def test_units_convert_to_si_once_for_the_simulator():
    si = to_simulator_microparameters(complete_microparameters({"em_gpa": 38.9, "t_mpa": 9.0}))
    assert si["young_modulus_pa"] == pytest.approx(38.9e9)
    assert si["tensile_strength_pa"] == pytest.approx(9.0e6)
    assert si["bond_friction_angle_deg"] == 18.0 and si["stiffness_ratio"] == 0.35
