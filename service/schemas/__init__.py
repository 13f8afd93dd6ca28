"""The API's request and response bodies (Pydantic), apart from the ORM models, one resource per module:

- requests: `calibration` (CalibrationRequest) and its parts, `lab_tests`, `parameters` (admissible values and
  search bounds), `sample`, `objective`, `uncertainty` (asked for and reported); `sensitivity` (SensitivityRequest
  and the noise floor and prediction requests that become one); `base` (StrictModel, their base);
- responses: `jobs` (created, summary, page), `evaluations`, `best`, `sensitivity_results`, `lab_files`.

Every public name of these modules is importable from `demcal.service.schemas` (`__all__`), the path the rest of
the code and the tests use."""

from __future__ import annotations

from demcal.service.schemas.base import StrictModel
from demcal.service.schemas.best import (
    BestBrazilianOut,
    BestOut,
    BestTestOut,
    BrazilianCurveOut,
    CurvesOut,
    MacroComparisonOut,
    ResolutionOut,
)
from demcal.service.schemas.calibration import CalibrationRequest
from demcal.service.schemas.evaluations import (
    AcceptedPointOut,
    BrazilianReplicateOut,
    BrazilianResultOut,
    EvaluationOut,
    EvaluationPage,
    ReplicateResultOut,
    TestResultOut,
    ValueTestResultOut,
)
from demcal.service.schemas.jobs import (
    CostEstimateOut,
    JobCreated,
    JobPage,
    JobSummary,
    ParameterStatistics,
    RunSummary,
    Status,
)
from demcal.service.schemas.lab_files import LabFilePreview, LabFileReport
from demcal.service.schemas.lab_tests import (
    MAX_DEVIATORIC_STRESS_MPA,
    MAX_POINTS_PER_TEST,
    MAX_TENSILE_STRENGTH_MPA,
    MAX_TESTS,
    BrazilianTestIn,
    LabTestIn,
    check_distinct_specimens,
    check_increasing_strain,
    stored_loading,
)
from demcal.service.schemas.objective import LabTestWeightsIn, ObjectiveIn
from demcal.service.schemas.parameters import PARAMETER_LIMITS, ParameterBoundsIn, check_parameter_values
from demcal.service.schemas.sample import MAX_REPLICATES, MAX_SPHERES, MIN_MEAN_RADIUS_MM, SampleIn
from demcal.service.schemas.sensitivity import (
    MAX_POINTS,
    MAX_REPEAT_NUDGE,
    MAX_REPEATS,
    MAX_SWEEP_VALUES,
    NoiseFloorRequest,
    PredictionRequest,
    SensitivityRequest,
)
from demcal.service.schemas.sensitivity_results import (
    DeterminismOut,
    PredictedTestOut,
    PredictionOut,
    SensitivityOut,
    SensitivityRowOut,
)
from demcal.service.schemas.uncertainty import (
    MAX_LOCAL_EVALUATIONS,
    ParameterIntervalOut,
    UncertaintyIn,
    UncertaintyMethod,
    UncertaintyOut,
)
from demcal.service.schemas.value_tests import ModulusTestIn, StrengthTestIn

__all__ = [
    "AcceptedPointOut", "BestBrazilianOut", "BestOut", "BestTestOut", "BrazilianCurveOut", "BrazilianReplicateOut",
    "BrazilianResultOut", "BrazilianTestIn", "CalibrationRequest", "CurvesOut", "DeterminismOut", "EvaluationOut",
    "CostEstimateOut", "EvaluationPage", "JobCreated", "JobPage", "JobSummary", "LabFilePreview", "LabFileReport",
    "LabTestIn",
    "LabTestWeightsIn", "MAX_DEVIATORIC_STRESS_MPA", "MAX_LOCAL_EVALUATIONS", "MAX_POINTS", "MAX_POINTS_PER_TEST",
    "MAX_REPEATS", "MAX_REPEAT_NUDGE", "MAX_REPLICATES", "MAX_SPHERES", "MAX_SWEEP_VALUES", "MAX_TENSILE_STRENGTH_MPA",
    "MAX_TESTS", "MIN_MEAN_RADIUS_MM", "MacroComparisonOut", "ModulusTestIn", "StrengthTestIn",
    "NoiseFloorRequest", "ObjectiveIn", "PARAMETER_LIMITS",
    "ParameterBoundsIn", "ParameterIntervalOut", "ParameterStatistics", "PredictedTestOut", "PredictionOut",
    "PredictionRequest", "ReplicateResultOut", "ResolutionOut", "RunSummary", "SampleIn", "SensitivityOut",
    "SensitivityRequest",
    "SensitivityRowOut", "Status", "StrictModel", "TestResultOut", "UncertaintyIn", "UncertaintyMethod",
    "UncertaintyOut", "ValueTestResultOut", "check_distinct_specimens", "check_increasing_strain",
    "check_parameter_values", "stored_loading",
]
