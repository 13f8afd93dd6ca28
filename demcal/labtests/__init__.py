"""Lab-test types whose results are values, not curves (peak strengths, elastic moduli): the registry.

`VALUE_TEST_TYPES` maps each type's name (its `LabTestType` value, as requests and storage spell it) to its
class; `value_test_from_dict` reads a stored test back. A new type is one module with a `ValueTest` subclass and
one entry here (docs/extending.md).
"""

from __future__ import annotations

from demcal.labtests.base import ValueScore, ValueTest
from demcal.labtests.moduli import ModulusTest
from demcal.labtests.strength import StrengthTest

VALUE_TEST_TYPES: dict[str, type[ValueTest]] = {
    StrengthTest.test_type.value: StrengthTest,
    ModulusTest.test_type.value: ModulusTest,
}


def value_test_from_dict(document: dict) -> ValueTest:
    return VALUE_TEST_TYPES[document["test_type"]].from_dict(document)


__all__ = ["VALUE_TEST_TYPES", "ModulusTest", "StrengthTest", "ValueScore", "ValueTest", "value_test_from_dict"]
