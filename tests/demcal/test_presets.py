import ast
from pathlib import Path

from demcal.presets import PACKING_SOLID_FRACTION

PACKING_SCRIPT = Path(__file__).resolve().parents[2] / "yade_scripts" / "packing.py"


def test_the_sphere_estimate_uses_the_solid_fraction_the_yade_script_packs_to():
    assignments = {node.targets[0].id: node.value for node in ast.parse(PACKING_SCRIPT.read_text()).body
                   if isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Name)}
    assert ast.literal_eval(assignments["PACKING_SOLID_FRACTION"]) == PACKING_SOLID_FRACTION
