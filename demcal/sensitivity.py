"""One-at-a-time sensitivity of R2 (thesis Table 3.5) and the determinism check (§3.2.8).

The plan: the base point first, then each swept microparameter through its
values with the others at the base, then `repeats` more runs of the base
point. Each point is an ordinary evaluation; the table groups them back.

Single-threaded Yade runs are bit-for-bit repeatable, so exact repeats always
show a spread of 0. The thesis's repeats were multithreaded and so differed by
round-off, and a DEM run is chaotic: a perturbation that small can grow into a
different fracture. `repeat_nudge_relative` stands in for that round-off. It
scales the base point by (1 + k·nudge) on repeat k, and the spread of R2 then
measures the objective's noise floor: the R2 below which two parameter sets
cannot be told apart.
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

from demcal.calibration import EvaluationRecord, evaluate_microparameters
from demcal.curves import LabTest
from demcal.executor import Simulator
from demcal.objective import ObjectiveSettings
from demcal.parameters import complete_microparameters


@dataclass(frozen=True)
class SensitivityPoint:
    microparameters: dict[str, float]
    varied: dict[str, float]
    """The swept microparameter and its value; empty for the base point and its repeats."""


def plan(
    base: Mapping[str, float], sweeps: Mapping[str, Sequence[float]], repeats: int, repeat_nudge_relative: float = 0.0,
    points: Sequence[Mapping[str, float]] = (),
) -> list[SensitivityPoint]:
    """`base` holds the values given for the base point; Table 3.2 completes it, φc following φb if not given.
    After the sweeps and the repeats come `points`, each completed by the base (their `varied` is the point)."""
    base_microparameters = complete_microparameters({}, base)
    planned = [SensitivityPoint(base_microparameters, {})]
    for name, values in sweeps.items():
        for value in values:
            planned.append(SensitivityPoint(complete_microparameters({name: value}, base), {name: value}))
    for k in range(1, repeats + 1):
        factor = 1.0 + k * repeat_nudge_relative
        planned.append(SensitivityPoint({name: value * factor for name, value in base_microparameters.items()}, {}))
    for point in points:
        planned.append(SensitivityPoint(complete_microparameters(dict(point), base), dict(point)))
    return planned


def first_given_point(sweeps: Mapping[str, Sequence[float]], repeats: int) -> int:
    """The index of the first of `plan`'s given `points`: after the base point, the sweeps and the repeats."""
    return 1 + sum(len(values) for values in sweeps.values()) + repeats


def run_sensitivity(
    lab_tests: Sequence[LabTest],
    simulator: Simulator,
    points: Sequence[SensitivityPoint],
    on_evaluation: Callable[[EvaluationRecord], None],
    should_stop: Callable[[], str | None] = lambda: None,
    done: int = 0,
    objective: ObjectiveSettings = ObjectiveSettings(),
    replicates: int = 1,
) -> str:
    """Evaluate the points from `done` on; returns 'completed' or the stop reason."""
    for index in range(done, len(points)):
        reason = should_stop()
        if reason:
            return reason
        point = points[index]
        on_evaluation(evaluate_microparameters(lab_tests, simulator, point.microparameters, point.varied, index,
                                               objective=objective, replicates=replicates))
    return "completed"


def determinism(base_r2_values: Sequence[float | None], repeat_nudge_relative: float = 0.0) -> dict:
    """Spread of R2 over the runs of the base point.

    Exact repeats: zero when the simulation is deterministic. Nudged repeats:
    the noise floor, and `deterministic` stays None (the runs differ on purpose).
    """
    values = [v for v in base_r2_values if v is not None]
    spread = max(values) - min(values) if values else None
    exact_and_enough = repeat_nudge_relative == 0.0 and len(values) > 1
    return {
        "runs": len(base_r2_values),
        "repeat_nudge_relative": repeat_nudge_relative,
        "r2_values": list(base_r2_values),
        "spread": spread,
        "standard_deviation": statistics.stdev(values) if len(values) > 1 else None,
        "deterministic": spread == 0.0 if exact_and_enough else None,
    }
