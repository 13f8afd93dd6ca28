"""A calibration's uncertainty: how the request asks for it (UncertaintyIn: the method, one of demcal.uncertainty's,
checked against its registry at import) and what a finished calibration reports (UncertaintyOut, with an interval
per free parameter)."""

from __future__ import annotations

from typing import Literal, get_args

from pydantic import BaseModel, Field

from demcal.service.schemas.base import StrictModel
from demcal.uncertainty import DEFAULT_FLOOR_MULTIPLE
from demcal.uncertainty import DEFAULT_METHOD as DEFAULT_UNCERTAINTY_METHOD
from demcal.uncertainty import METHODS as UNCERTAINTY_METHODS

MAX_LOCAL_EVALUATIONS = 200


# Spelt out for the type checker; checked against the core's registry at import.
UncertaintyMethod = Literal["surrogate posterior", "indistinguishable set", "noise likelihood"]
assert set(get_args(UncertaintyMethod)) == set(UNCERTAINTY_METHODS), "UncertaintyMethod must list the methods"


class UncertaintyIn(StrictModel):
    """How the finished calibration's interval per parameter is found (demcal.uncertainty; its coverage of the
    truth is measured in docs/benchmarks.md)."""

    method: UncertaintyMethod = Field(
        DEFAULT_UNCERTAINTY_METHOD, description="surrogate posterior: the 2.5–97.5 % credible intervals of the "
        "posterior of a Gaussian-process surrogate of every evaluation's peak σd, strain and εv at the peak, modulus "
        "and tensile strength, with a likelihood whose variance is their learned noise (samples, correlations and "
        "predictive bands in `posterior`); indistinguishable set: the range of the evaluated points whose R2 is "
        "within floor_multiple × the expected floor of the best; noise likelihood: mean ± 2 sd of all evaluated "
        "points weighted by exp(−ΔR2 / (floor_multiple × floor))",
    )
    floor_multiple: float = Field(DEFAULT_FLOOR_MULTIPLE, gt=0.0, le=100.0)
    local_evaluations: int = Field(
        0, ge=0, le=MAX_LOCAL_EVALUATIONS, description="after the search, this many evaluations in a Latin "
        "hypercube around its best (± 15 % of each bound's width), so that the interval rests on the best's "
        "neighbourhood, which a global search visits sparsely",
    )


class ParameterIntervalOut(BaseModel):
    best: float
    lower: float
    upper: float
    share_of_bounds: float
    """(upper − lower) / the width of the parameter's search bounds."""


class UncertaintyOut(BaseModel):
    """How far a finished calibration can be trusted (demcal.uncertainty; docs/benchmarks.md for its coverage)."""

    method: str
    floor_multiple: float
    """z: points with R2 ≤ best + z × expected_floor cannot be told from the best."""
    replicates: int
    model_noise: float | None
    """R2 of one replicate packing against another, median over the best evaluations."""
    lab_noise: float | None
    """R2 of one lab specimen against another at the same σ3; null without two specimens at one σ3."""
    expected_floor: float | None
    """R2 the truth itself is expected to score against these lab curves: the largest of the two noises and the
    best fit's own R2."""
    best_r2: float | None
    threshold: float | None
    indistinguishable: list[int]
    """Evaluation indices within the threshold."""
    effective_points: float | None = None
    """How many evaluated points the likelihood weights exp(−ΔR2 / (z × floor)) amount to."""
    intervals: dict[str, ParameterIntervalOut]
    warnings: list[str]
    reason: str | None
    """Why there is no interval, when there is none."""
    posterior: dict | None = None
    """With the surrogate posterior: its credible intervals per level ("50", "90", "95"), mean, median, std,
    correlation matrix (in `parameters` order), up to 400 equally weighted samples, the 95 % predictive band of
    every lab value (`covers_lab`), the trade-offs between parameters and the noise's scale factor (birge_ratio)."""
