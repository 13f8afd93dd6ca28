"""The microparameters as a request names them: the physically admissible range of each (PARAMETER_LIMITS, whatever
the search bounds), the check every given value passes (`check_parameter_values`: a known name, a finite value in
that range, a plausible modulus) and a free parameter's search bounds (ParameterBoundsIn: lower < upper, start within
them)."""

from __future__ import annotations

import math

from pydantic import Field, model_validator

from demcal.parameters import MICROPARAMETERS, PARAMETER_NAMES
from demcal.service import plausibility
from demcal.service.schemas.base import StrictModel

# Physically admissible values, whatever the search bounds.
PARAMETER_LIMITS: dict[str, tuple[float, float]] = {
    "em_gpa": (0.0, 2000.0),
    "ks_kn": (0.0, 10.0),
    "t_mpa": (0.0, 10_000.0),
    "c_mpa": (0.0, 10_000.0),
    "phi_b_deg": (0.0, 89.0),
    "phi_c_deg": (0.0, 89.0),
    "damping": (0.0, 0.99),
}


def check_parameter_values(name: str, values: list[float]) -> None:
    if name not in MICROPARAMETERS:
        raise ValueError(f"unknown parameter {name!r}; known: {', '.join(PARAMETER_NAMES)}")
    low, high = PARAMETER_LIMITS[name]
    for value in values:
        if not (low <= value <= high) or not math.isfinite(value):
            raise ValueError(f"{name} = {value:g} is outside its admissible range [{low:g}, {high:g}]")
        plausibility.check_modulus(name, value)


class ParameterBoundsIn(StrictModel):
    lower: float
    upper: float
    start: float | None = Field(default=None,
                                description="first point of the search; the middle of the bounds if absent")

    @model_validator(mode="after")
    def _ordered(self) -> "ParameterBoundsIn":
        if not self.lower < self.upper:
            raise ValueError(f"lower ({self.lower:g}) must be below upper ({self.upper:g})")
        if self.start is not None and not self.lower <= self.start <= self.upper:
            raise ValueError(f"start ({self.start:g}) must lie within [{self.lower:g}, {self.upper:g}]")
        return self
