"""Lab-test types beyond the compression curves: the registries.

`VALUE_TEST_TYPES` maps each type whose results are values read off a compression simulation (peak strengths,
elastic moduli) to its `ValueTest` class; `SIMULATED_TEST_TYPES` each type with a simulation of its own (the
Brazilian disc) to its `SimulatedTest` class. Both are keyed by the type's name, as requests and storage spell it;
`value_test_from_dict` and `simulated_test_from_dict` read a stored test back. A new type is one module with its
subclass and one entry here (docs/extending.md).
"""

from __future__ import annotations

from demcal.labtests.base import ValueScore, ValueTest
from demcal.labtests.brazilian import BrazilianScore, BrazilianTest
from demcal.labtests.moduli import ModulusTest
from demcal.labtests.simulated import SimulatedScore, SimulatedTest
from demcal.labtests.strength import StrengthTest

VALUE_TEST_TYPES: dict[str, type[ValueTest]] = {
    StrengthTest.test_type.value: StrengthTest,
    ModulusTest.test_type.value: ModulusTest,
}

SIMULATED_TEST_TYPES: dict[str, type[SimulatedTest]] = {
    BrazilianTest.test_type: BrazilianTest,
}


def value_test_from_dict(document: dict) -> ValueTest:
    return VALUE_TEST_TYPES[document["test_type"]].from_dict(document)


def simulated_test_from_dict(document: dict) -> SimulatedTest:
    return SIMULATED_TEST_TYPES[document["test_type"]].from_dict(document)


def simulated_test_type(simulation: str) -> type[SimulatedTest] | None:
    """The registered type whose simulation this is (the first, where types share one); None for none."""
    return next((kind for kind in SIMULATED_TEST_TYPES.values() if kind.simulation == simulation), None)


__all__ = ["SIMULATED_TEST_TYPES", "VALUE_TEST_TYPES", "BrazilianScore", "BrazilianTest", "ModulusTest",
           "SimulatedScore", "SimulatedTest", "StrengthTest", "ValueScore", "ValueTest", "simulated_test_from_dict",
           "simulated_test_type", "value_test_from_dict"]
