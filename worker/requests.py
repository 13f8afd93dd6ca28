"""A stored request read back as the core's domain objects: what the worker runs.

A request is replayed as it was stored: a field added later gets the default
that reproduces the old behaviour here (named at each reader), so that a
calibration interrupted before an upgrade resumes identically after it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from demcal import sensitivity
from demcal.calibration import CalibrationProblem
from demcal.curves import BrazilianTest, LabTest, TriaxialCurves
from demcal.objective import LabTestWeights, ObjectiveSettings
from demcal.optimizer import OptimizerSettings
from demcal.presets import LoadingProtocol, SampleGeometry


@dataclass(frozen=True)
class CalibrationJob:
    problem: CalibrationProblem
    settings: OptimizerSettings
    sample: SampleGeometry
    independent_runs: int
    random_starts: bool
    uncertainty: dict
    """How the interval is found: the request's `uncertainty` (method, floor_multiple)."""
    loading: LoadingProtocol = LoadingProtocol()

    def run_settings(self, run: int) -> OptimizerSettings:
        return replace(self.settings, seed=self.settings.seed + run)

    def run_start(self, run: int) -> list[float]:
        return self.problem.start_point(self.settings.seed + run if self.random_starts else None)


def lab_tests_from_request(request: dict) -> list[LabTest]:
    return [
        LabTest(
            test["confining_pressure_mpa"],
            TriaxialCurves.from_lists(test["axial_strain"], test["deviatoric_stress_mpa"], test["volumetric_strain"]),
        )
        for test in request["tests"]
    ]


def brazilian_tests_from_request(request: dict) -> list[BrazilianTest]:
    # Jobs stored before Brazilian tests existed have none.
    return [BrazilianTest.from_dict(test) for test in request.get("brazilian_tests", [])]


def objective_from_request(request: dict) -> ObjectiveSettings:
    # Jobs stored before the objective was a choice have none: the thesis's R2 (and before test weights, the
    # triaxial tests' plain mean, which the default weights give).
    stored = dict(request.get("objective", {}))
    weights = LabTestWeights(**stored.pop("test_weights", {}))
    return ObjectiveSettings(**stored, test_weights=weights)


def uncertainty_from_request(request: dict) -> dict:
    # Jobs stored before the interval was a choice have none: the defaults.
    return request.get("uncertainty", {})


def replicates_from_request(request: dict) -> int:
    # Jobs stored before replicates existed ran on one packing.
    return request["sample"].get("replicates", 1)


def loading_from_request(request: dict) -> LoadingProtocol:
    # Jobs stored before the strain limit followed the lab ran to the thesis's fixed 0.7 %.
    return LoadingProtocol(**request.get("loading", {}))


def sample_from_request(request: dict) -> SampleGeometry:
    sample = request["sample"]
    return SampleGeometry(
        sample["width_mm"], sample["height_mm"], sample["mean_radius_mm"], sample["radius_fuzz"], sample["packing_seed"]
    )


def job_from_request(request: dict) -> CalibrationJob:
    parameters = request["parameters"]
    problem = CalibrationProblem(
        lab_tests=lab_tests_from_request(request),
        brazilian_tests=brazilian_tests_from_request(request),
        bounds={name: (b["lower"], b["upper"]) for name, b in parameters.items()},
        start={name: b["start"] for name, b in parameters.items() if b.get("start") is not None},
        fixed=request.get("fixed", {}),
        objective=objective_from_request(request),
        replicates=replicates_from_request(request),
        stop_within_noise_chains=request["optimizer"].get("stop_within_noise_chains"),
        local_evaluations=uncertainty_from_request(request).get("local_evaluations", 0),
    )
    optimizer = request["optimizer"]
    settings = OptimizerSettings(
        method=optimizer.get("method", "gsa"),
        # Requests stored before demcal sampled GSA's visits as scipy does keep their sampler, to replay.
        visiting_distribution=optimizer.get("visiting_distribution", "student_t_legacy"),
        visiting_q=optimizer["visiting_q"],
        acceptance_q=optimizer["acceptance_q"],
        initial_temperature=optimizer["initial_temperature"],
        max_chains=optimizer["max_chains"],
        seed=optimizer["seed"],
        target_r2=optimizer["target_r2"],
        max_evaluations=optimizer["max_evaluations"],
        # Exact: a job stored before it existed proposes the same points with it, so resumes use it too.
        early_stopping=optimizer.get("early_stopping", True),
    )
    return CalibrationJob(problem, settings, sample_from_request(request), optimizer.get("independent_runs", 1),
               optimizer.get("random_starts", False), uncertainty_from_request(request), loading_from_request(request))


@dataclass(frozen=True)
class SensitivityJob:
    """A one-at-a-time sweep (or the noise floor's repeats): its points, in the order they are evaluated."""

    lab_tests: list[LabTest]
    sample: SampleGeometry
    loading: LoadingProtocol
    points: list[sensitivity.SensitivityPoint]
    objective: ObjectiveSettings
    replicates: int


def sensitivity_job_from_request(request: dict) -> SensitivityJob:
    return SensitivityJob(
        lab_tests_from_request(request), sample_from_request(request), loading_from_request(request),
        sensitivity.plan(request["base"], request["sweeps"], request["repeats"],
                         request.get("repeat_nudge_relative", 0.0)),
        objective_from_request(request), replicates_from_request(request),
    )
