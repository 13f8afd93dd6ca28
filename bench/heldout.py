"""The held-out-specimen problems: truths, and "lab" curves made on packings the model never uses.

A real specimen is never the model's packing, so a benchmark that makes its lab
curves on the model's own packing scores the truth exactly 0 and measures
nothing a lab team meets. Here the model's packings are seeds 1, 2, … and the
lab specimens are seeds 101, 102, …; every truth lies within the thesis's
bounds; the benchmark is never tuned to one of them.
"""

from __future__ import annotations

from demcal.parameters import complete_microparameters

FREE_BOUNDS = {"phi_b_deg": (10.0, 50.0), "t_mpa": (1.0, 15.0), "em_gpa": (5.0, 120.0)}
THESIS_START = {"phi_b_deg": 31.4, "t_mpa": 9.0, "em_gpa": 38.9}
PRESSURES_MPA = (1.0, 5.0, 10.0)
LAB_PACKING_SEEDS = (101, 102)
MODEL_FIRST_PACKING_SEED = 1

TRUTHS: dict[str, dict[str, float]] = {
    "table32": {"phi_b_deg": 18.0, "t_mpa": 4.5, "em_gpa": 50.0},
    "stiff": {"phi_b_deg": 25.0, "t_mpa": 3.0, "em_gpa": 80.0},
    # Far from the thesis's start point (31.4°, 9.0 MPa, 38.9 GPa) on all three, as the other two are.
    "frictional": {"phi_b_deg": 40.0, "t_mpa": 10.0, "em_gpa": 20.0},
}


def truth_microparameters(name: str) -> dict[str, float]:
    return complete_microparameters(TRUTHS[name])
