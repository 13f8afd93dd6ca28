"""What a calibration will cost, before it runs: core-hours and wall time from the measured cost law.

Contract: `calibration_cost(...)` returns a `CostEstimate` for a sample, its tests, its evaluations and the
simulations that can run at once. It is an estimate from the measurements in docs/scale.md, not a bound: one test
costs c(N) · N · (iterations per mm of height at its σ3) · H, with c the Yade CPU per sphere-iteration measured
at the presets' sizes on one core of the machine docs/scale.md names (a cluster's cores may be faster or slower).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from demcal.presets import BrazilianProtocol, SampleGeometry

MEASURED_SPHERES = (478, 1615, 5203, 41622)
MICROSECONDS_PER_SPHERE_ITERATION = (0.90, 0.905, 1.69, 2.84)
"""Yade CPU per sphere and iteration at the tiny, small, medium and paper presets, one core of the 2026-12-24
sandbox: the mean over each one's UCS and triaxials at σ3 = 1 and 10 MPa at Table 3.2 (bench/test_type_costs.py,
docs/data/test_type_costs.json); at paper over its UCS test (2.73) and its triaxial at 1 MPa (2.96), each measured
whole (bench/paper_run.py, docs/scale.md). It doubles from small to medium and grows again to paper: the scene
outgrows the processor's caches."""
ITERATIONS_PER_MM = ((0.0, 269.0), (1.0, 355.0), (5.0, 540.0), (10.0, 662.0))
"""(σ3 MPa, loading iterations per mm of the sample's height): the same at every preset, since the platen's velocity
and the time step are (measured at 0, 1 and 10 MPa on tiny, small and medium, 5 MPa on tiny and small); linear
between, and beyond 10 MPa with the last slope. Iterations do not depend on the machine."""
CONFINEMENT_ITERATIONS = 300
DISC_ITERATIONS_PER_MM = 240.0
"""The 15 mm disc's 3,420 iterations and the 22 mm disc's 5,600, over their diameters."""


def microseconds_per_sphere_iteration(spheres: int) -> float:
    """c(N): linear in log N between the measured sizes, held at the nearest one outside them (beyond the largest
    measured, a lower estimate: c still grows there)."""
    return float(np.interp(math.log(max(spheres, 1)), np.log(MEASURED_SPHERES), MICROSECONDS_PER_SPHERE_ITERATION))


def iterations_per_mm(confining_pressure_mpa: float) -> float:
    pressures, iterations = zip(*ITERATIONS_PER_MM, strict=True)
    if confining_pressure_mpa <= pressures[-1]:
        return float(np.interp(confining_pressure_mpa, pressures, iterations))
    slope = (iterations[-1] - iterations[-2]) / (pressures[-1] - pressures[-2])
    return iterations[-1] + slope * (confining_pressure_mpa - pressures[-1])


def simulation_core_seconds(geometry: SampleGeometry, confining_pressure_mpa: float | None) -> float:
    """One simulation's Yade CPU: a compression test at σ3 (0: unconfined), or the Brazilian disc (None)."""
    if confining_pressure_mpa is None:
        disc = geometry.brazilian_disc(BrazilianProtocol())
        spheres = round(disc.estimated_spheres() * math.pi / 4)  # the disc cut from its D × t × D box
        iterations = DISC_ITERATIONS_PER_MM * disc.width_mm
    else:
        spheres = geometry.estimated_spheres()
        iterations = iterations_per_mm(confining_pressure_mpa) * geometry.height_mm + \
            (CONFINEMENT_ITERATIONS if confining_pressure_mpa > 0 else 0)
    return microseconds_per_sphere_iteration(spheres) * 1e-6 * spheres * iterations


@dataclass(frozen=True)
class CostEstimate:
    simulations: int
    core_hours: float
    wall_hours: float
    parallel_simulations: int
    """The simulations the estimate lets run at once."""
    slowest_simulation_hours: float

    def plus(self, other: "CostEstimate") -> "CostEstimate":
        """This and `other` run one after the other (a cheap sample's design, then the calibration's sample)."""
        return CostEstimate(self.simulations + other.simulations, self.core_hours + other.core_hours,
                            self.wall_hours + other.wall_hours, self.parallel_simulations,
                            max(self.slowest_simulation_hours, other.slowest_simulation_hours))

    def sentence(self) -> str:
        return (f"about {_round(self.core_hours)} core-hours in {self.simulations} simulations; about "
                f"{_round(self.wall_hours)} h with {self.parallel_simulations} simulations at once (the slowest "
                f"takes about {_round(self.slowest_simulation_hours)} h)")


def calibration_cost(geometry: SampleGeometry, confining_pressures_mpa: Sequence[float], brazilian: bool,
                     replicates: int, evaluations: int, points_per_round: int, parallel_simulations: int,
                     extra_point_packings: int = 0) -> CostEstimate:
    """`evaluations` points (all runs, the local exploration included), `points_per_round` of them at once (1 for
    GSA and TPE, q for the bayesian method), each simulating every distinct σ3 (and the disc) on `replicates`
    packings; `extra_point_packings` more single-point packings in all (the bayesian scatter points). A round takes
    the longer of its slowest simulation and its CPU over the simulations at once."""
    runs: list[float | None] = [*dict.fromkeys(confining_pressures_mpa)] + ([None] if brazilian else [])
    seconds = [simulation_core_seconds(geometry, p) for p in runs]
    per_packing = sum(seconds)
    per_point = per_packing * replicates
    total = evaluations * per_point + extra_point_packings * per_packing
    rounds = math.ceil(evaluations / max(points_per_round, 1))
    round_cpu = per_point * min(points_per_round, evaluations)
    at_once = max(parallel_simulations, 1)
    round_wall = max(max(seconds, default=0.0), round_cpu / at_once)
    wall = rounds * round_wall + extra_point_packings * per_packing / at_once
    return CostEstimate(simulations=evaluations * len(runs) * replicates + extra_point_packings * len(runs),
                        core_hours=total / 3600, wall_hours=wall / 3600, parallel_simulations=at_once,
                        slowest_simulation_hours=max(seconds, default=0.0) / 3600)


def _round(hours: float) -> str:
    """Two significant figures, as an estimate deserves."""
    if hours <= 0:
        return "0"
    return f"{float(f'{hours:.2g}'):g}"
