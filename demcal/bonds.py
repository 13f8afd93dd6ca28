"""What an evaluation's bond diagnostics say: the warning that a sample lost most of its bonds before loading."""

from __future__ import annotations

from demcal.calibration import EvaluationRecord
from demcal.labtests import simulated_test_type

BOND_SURVIVAL_WARNING = 0.5
"""Below this fraction of bonds intact at the start of loading, the sample is a granular packing, not a rock: a
fit is then almost surely an artefact."""


def bond_warnings(record: EvaluationRecord, index: int) -> dict[str, str]:
    """For each σ3 whose sample lost most bonds before loading: a key that is the same at every
    evaluation (a job keeps the first warning per key), and the warning."""
    warnings = {}
    for outcome in record.outcomes:
        created = outcome.diagnostics.get("bonds_created")
        intact = outcome.diagnostics.get("bonds_at_loading_start")
        if created and intact is not None and intact / created < BOND_SURVIVAL_WARNING:
            test = f"σ3 = {outcome.confining_pressure_mpa:g} MPa: samples" if outcome.simulation is None else \
                _samples(outcome.simulation)
            key = f"{test} lose most bonds before loading"
            warnings[key] = (f"{key} (evaluation {index}: {intact} of {created} intact); the fit may describe "
                             "a granular packing, not a bonded rock")
    return warnings


def _samples(simulation: str) -> str:
    kind = simulated_test_type(simulation)
    return kind.samples if kind is not None else f"{simulation} samples"
