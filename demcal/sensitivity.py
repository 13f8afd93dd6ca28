"""One-at-a-time sensitivity of R2 (thesis Table 3.5) and the determinism check (§3.2.8).

The plan: the base point first, then each swept microparameter through its
values with the others at the base, then `repeats` more runs of the base
point. Each point is an ordinary evaluation; the table groups them back.
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

from demcal.calibration import EvaluationRecord, Simulator, evaluate_microparameters
from demcal.curves import LabTest
from demcal.parameters import complete_microparameters


@dataclass(frozen=True)
class SensitivityPoint:
    microparameters: dict[str, float]
    varied: dict[str, float]
    """The swept microparameter and its value; empty for the base point and its repeats."""


def plan(base: Mapping[str, float], sweeps: Mapping[str, Sequence[float]], repeats: int) -> list[SensitivityPoint]:
    """`base` holds the values given for the base point; Table 3.2 completes it, φc following φb if not given."""
    base_point = SensitivityPoint(complete_microparameters({}, base), {})
    points = [base_point]
    for name, values in sweeps.items():
        for value in values:
            points.append(SensitivityPoint(complete_microparameters({name: value}, base), {name: value}))
    return points + [base_point] * repeats


def run_sensitivity(
    lab_tests: Sequence[LabTest],
    simulator: Simulator,
    points: Sequence[SensitivityPoint],
    on_evaluation: Callable[[EvaluationRecord], None],
    should_stop: Callable[[], str | None] = lambda: None,
    done: int = 0,
) -> str:
    """Evaluate the points from `done` on; returns 'completed' or the stop reason."""
    for index in range(done, len(points)):
        reason = should_stop()
        if reason:
            return reason
        point = points[index]
        on_evaluation(evaluate_microparameters(lab_tests, simulator, point.microparameters, point.varied, index))
    return "completed"


def determinism(base_r2_values: Sequence[float | None]) -> dict:
    """Spread of R2 over identical runs of the base point: zero when the simulation is deterministic."""
    values = [v for v in base_r2_values if v is not None]
    spread = max(values) - min(values) if values else None
    return {
        "runs": len(base_r2_values),
        "r2_values": list(base_r2_values),
        "spread": spread,
        "standard_deviation": statistics.stdev(values) if len(values) > 1 else None,
        "deterministic": spread == 0.0 if len(values) > 1 else None,
    }
