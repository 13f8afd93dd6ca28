"""A stored request (storage/stored_requests.py) read back as the core's domain objects: what the worker runs.

A request is replayed as it was stored: the stored models require every field, and the migrations give the jobs
stored before a field existed the value that reproduces how they ran, so that a calibration interrupted before an
upgrade resumes identically after it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from demcal import sensitivity
from demcal.calibration import CalibrationProblem
from demcal.curves import LabTest, TriaxialCurves
from demcal.labtests import BrazilianTest, value_test_from_dict
from demcal.objective import LabTestWeights, ObjectiveSettings
from demcal.optimizer import OptimizerSettings
from demcal.presets import LoadingProtocol, SampleGeometry
from demcal.scatter_prior import scatter_prior_for
from demcal.storage.stored_requests import StoredCalibrationRequest, StoredSensitivityRequest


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

    @property
    def simulations_per_point(self) -> int:
        return self.problem.simulations_per_point

    def run_settings(self, run: int) -> OptimizerSettings:
        return replace(self.settings, seed=self.settings.seed + run)

    def run_start(self, run: int) -> list[float]:
        return self.problem.start_point(self.settings.seed + run if self.random_starts else None)


def lab_tests_from_request(request: StoredCalibrationRequest | StoredSensitivityRequest) -> list[LabTest]:
    return [LabTest(test.confining_pressure_mpa,
                    TriaxialCurves.from_lists(test.axial_strain, test.deviatoric_stress_mpa, test.volumetric_strain))
            for test in request.tests]


def objective_from_request(request: StoredCalibrationRequest | StoredSensitivityRequest) -> ObjectiveSettings:
    return ObjectiveSettings(pre_peak_fraction=request.objective.pre_peak_fraction,
                             test_weights=LabTestWeights(**request.objective.test_weights.model_dump()))


def sample_from_request(request: StoredCalibrationRequest | StoredSensitivityRequest) -> SampleGeometry:
    return request.sample.geometry()


def loading_from_request(request: StoredCalibrationRequest | StoredSensitivityRequest) -> LoadingProtocol:
    return LoadingProtocol(max_axial_strain=request.loading.max_axial_strain)


def job_from_request(stored: dict) -> CalibrationJob:
    request = StoredCalibrationRequest.model_validate(stored)
    optimizer = request.optimizer
    sample = sample_from_request(request)
    problem = CalibrationProblem(
        lab_tests=lab_tests_from_request(request),
        simulated_tests=[BrazilianTest.from_dict(test.model_dump()) for test in request.brazilian_tests],
        value_tests=[value_test_from_dict(test.model_dump()) for test in request.value_tests],
        bounds={name: (b.lower, b.upper) for name, b in request.parameters.items()},
        start={name: b.start for name, b in request.parameters.items() if b.start is not None},
        fixed=dict(request.fixed),
        objective=objective_from_request(request),
        replicates=request.sample.replicates,
        stop_within_noise_chains=optimizer.stop_within_noise_chains,
        local_evaluations=request.uncertainty.local_evaluations,
        scatter_prior=scatter_prior_for(sample),
    )
    settings = OptimizerSettings(method=optimizer.method, seed=optimizer.seed, target_r2=optimizer.target_r2,
                                 max_evaluations=optimizer.max_evaluations, early_stopping=optimizer.early_stopping,
                                 method_settings=optimizer.method_settings())
    return CalibrationJob(problem, settings, sample, optimizer.independent_runs,
                          optimizer.random_starts, request.uncertainty.model_dump(), loading_from_request(request))


@dataclass(frozen=True)
class SensitivityJob:
    """A one-at-a-time sweep (or the noise floor's repeats): its points, in the order they are evaluated."""

    lab_tests: list[LabTest]
    sample: SampleGeometry
    loading: LoadingProtocol
    points: list[sensitivity.SensitivityPoint]
    objective: ObjectiveSettings
    replicates: int


def sensitivity_job_from_request(stored: dict) -> SensitivityJob:
    request = StoredSensitivityRequest.model_validate(stored)
    return SensitivityJob(
        lab_tests_from_request(request), sample_from_request(request), loading_from_request(request),
        sensitivity.plan(request.base, request.sweeps, request.repeats, request.repeat_nudge_relative,
                         request.points),
        objective_from_request(request), request.sample.replicates,
    )
