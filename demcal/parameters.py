"""The JCFpm microparameters demcal calibrates, with their units and defaults.

Values travel through demcal in the units a rock mechanic types (GPa, MPa,
degrees), the unit being part of each name (`em_gpa`). They are converted to
SI exactly once, in `to_simulator_microparameters`, where they leave for Yade.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping


@dataclass(frozen=True)
class Microparameter:
    name: str
    symbol: str
    description: str
    unit: str
    default: float
    """Table 3.2 of the thesis (Fontainebleau sandstone synthetic rock)."""
    thesis_bounds: tuple[float, float]
    """The search range the thesis used (Table 3.5 and section 4.1)."""
    simulator_key: str
    to_si: float
    """Factor from `unit` to the SI value the Yade script expects."""


MICROPARAMETERS: dict[str, Microparameter] = {
    p.name: p
    for p in (
        Microparameter("em_gpa", "Em", "contact Young's modulus", "GPa", 50.0, (5.0, 120.0),
                       "young_modulus_pa", 1e9),
        Microparameter("ks_kn", "ks/kn", "shear to normal contact stiffness ratio", "1", 0.35, (0.25, 1.0),
                       "stiffness_ratio", 1.0),
        Microparameter("t_mpa", "t", "bond tensile strength", "MPa", 4.5, (1.0, 15.0),
                       "tensile_strength_pa", 1e6),
        Microparameter("c_mpa", "c", "bond cohesion (shear strength)", "MPa", 45.0, (10.0, 55.0),
                       "cohesion_pa", 1e6),
        Microparameter("phi_b_deg", "φb", "bond friction angle", "degree", 18.0, (10.0, 50.0),
                       "bond_friction_angle_deg", 1.0),
        Microparameter("phi_c_deg", "φc", "residual friction angle after bond breakage", "degree", 18.0,
                       (10.0, 50.0), "residual_friction_angle_deg", 1.0),
        Microparameter("damping", "λd", "numerical (non-viscous) damping", "1", 0.4, (0.015, 0.8),
                       "damping", 1.0),
    )
}

PARAMETER_NAMES = tuple(MICROPARAMETERS)


def complete_microparameters(
    free_values: Mapping[str, float], fixed_values: Mapping[str, float] | None = None
) -> dict[str, float]:
    """All seven microparameters: the free ones, then the fixed ones, then Table 3.2.

    As in the thesis's Yade version, φc follows φb unless φc is given (free
    or fixed), so calibrating φb alone keeps the two tied.
    """
    fixed_values = dict(fixed_values or {})
    values = {name: p.default for name, p in MICROPARAMETERS.items()}
    values.update(fixed_values)
    values.update(free_values)
    if "phi_c_deg" not in free_values and "phi_c_deg" not in fixed_values:
        values["phi_c_deg"] = values["phi_b_deg"]
    return values


def to_simulator_microparameters(values: Mapping[str, float]) -> dict[str, float]:
    """The SI dictionary the Yade script reads (`microparameters` of its input)."""
    return {
        MICROPARAMETERS[name].simulator_key: float(value) * MICROPARAMETERS[name].to_si
        for name, value in values.items()
    }
