"""A job's evaluations as the API shows them: each with its parameters, R2 and the result of every lab test per
replicate (EvaluationOut), a page of them (EvaluationPage) and a point its optimizer accepted (AcceptedPointOut)."""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel

from demcal.statuses import EvaluationStatus


class ReplicateResultOut(BaseModel):
    """One of the model's packings for this test's σ3."""

    replicate: int
    r2: float | None
    """This test against this replicate alone."""
    failure_reason: str | None
    duration_s: float
    diagnostics: dict


class TestResultOut(BaseModel):
    test_type: Literal["triaxial", "ucs"]
    """ucs at σ3 = 0."""
    confining_pressure_mpa: float
    r2: float | None
    r2_deviatoric_stress: float | None
    r2_volumetric_strain: float | None
    peak_stress_term: float | None = None
    """((peak σd simulated − lab) / lab)², when the objective has a pre_peak_fraction."""
    status: EvaluationStatus
    failure_reason: str | None
    duration_s: float
    diagnostics: dict
    """Of replicate 0; every replicate's are in `replicates`."""
    log_tail: str | None
    replicates: list[ReplicateResultOut] = []
    """With sample.replicates ≥ 2; the test's r2 is against the replicates' mean curve."""


class BrazilianReplicateOut(BaseModel):
    replicate: int
    tensile_strength_mpa: float | None
    failure_reason: str | None
    duration_s: float
    diagnostics: dict


class BrazilianResultOut(BaseModel):
    """One Brazilian lab test against the simulated discs (one per replicate packing)."""

    test_type: Literal["brazilian"] = "brazilian"
    lab_tensile_strength_mpa: float | None
    simulated_tensile_strength_mpa: float | None
    """With replicates: their mean."""
    r2: float | None
    """((simulated − lab) / lab)², this test's term in the objective."""
    status: EvaluationStatus
    failure_reason: str | None
    duration_s: float
    diagnostics: dict
    """Of replicate 0 (bonds, time step, iterations, the splitting measure); every replicate's are in
    `replicates`."""
    log_tail: str | None
    replicates: list[BrazilianReplicateOut] = []


class ValueTestResultOut(BaseModel):
    """One value test (a peak strength, or moduli) against the model's compression test at its σ3."""

    test_type: Literal["strength", "moduli"]
    confining_pressure_mpa: float
    lab_test: dict
    """The test as submitted (its stored form)."""
    lab_values: dict[str, float]
    """What is scored, by name: the peak σd (σ1 − σ3) of a strength; E (GPa) and ν of moduli."""
    simulated_values: dict[str, float] | None
    """The same read off the model's curves (their mean over replicates); null where they could not be."""
    r2: float | None
    """The mean of the values' ((simulated − lab) / lab)², this test's term in the objective."""
    status: EvaluationStatus
    failure_reason: str | None
    duration_s: float
    diagnostics: dict


class EvaluationOut(BaseModel):
    index: int
    """Order of completion in the calibration."""
    run: int
    run_index: int
    """Order within its run."""
    optimizer_fields: dict[str, float]
    """The optimizer's own bookkeeping: GSA's Markov chain (0 is the start point) and visiting temperature;
    TPE's trial number."""
    parameters: dict[str, float]
    microparameters: dict[str, float]
    r2: float | None
    r2_lower_bound: float | None = None
    """For an evaluation stopped early (status stopped_early, r2 null): what its R2 certainly is at least, from its
    curves so far; the value its optimizer was told."""
    replicate_noise: float | None = None
    """With replicates: the R2 one replicate scores against another (mean over pairs), this evaluation's noise:
    what the truth itself would score against a specimen made on another packing."""
    status: EvaluationStatus
    failure_reason: str | None
    duration_s: float
    cpu_seconds: float | None = None
    """CPU time of its simulations, all tests together (null for evaluations stored before revision 0007)."""
    created_at: datetime
    tests: list[TestResultOut]
    brazilian_tests: list[BrazilianResultOut] = []
    value_tests: list[ValueTestResultOut] = []


class EvaluationPage(BaseModel):
    items: list[EvaluationOut]
    next_after: int | None
    """Pass as `after` to get the following page; null when this page was the last one stored."""


class AcceptedPointOut(BaseModel):
    index: int
    run: int
    evaluation_index: int
    optimizer_fields: dict[str, float]
    r2: float
    parameters: dict[str, float]
