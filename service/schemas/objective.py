"""How a request's simulated tests are scored against the lab's (ObjectiveIn): the weight of each test type and the
optional pre-peak variant of R2."""

from __future__ import annotations

from pydantic import Field

from demcal.service.schemas.base import StrictModel


class LabTestWeightsIn(StrictModel):
    """The weight of each test type in the objective's weighted mean (docs/lab_tests.md)."""

    triaxial: float = Field(1.0, ge=0.0, le=1000.0)
    ucs: float = Field(1.0, ge=0.0, le=1000.0)
    brazilian: float = Field(0.5, ge=0.0, le=1000.0, description="a strength weighs like one curve pair by default")
    strength: float = Field(0.5, ge=0.0, le=1000.0, description="per peak strength: like one curve pair by default")
    moduli: float = Field(0.5, ge=0.0, le=1000.0, description="per value (E, ν) of a moduli test: like one curve "
                          "pair by default")


class ObjectiveIn(StrictModel):
    """How a simulated test is scored against the lab's."""

    test_weights: LabTestWeightsIn = Field(default_factory=LabTestWeightsIn)

    pre_peak_fraction: float | None = Field(
        None, ge=0.3, le=1.0, description="null: the thesis's R2 over the whole curves. A fraction such as 0.8: "
        "R2 of the curves only up to the lab's onset of dilatancy (its maximum of εv) and at most that fraction "
        "of its strain at peak σd, plus the squared relative error of the peak σd. Small samples are chaotic from "
        "the onset of dilatancy on (a 1e-6 nudge costs R2 ≈ 1e-2); this variant leaves that stretch out"
    )
