"""An analytic stand-in for Yade, for unit tests of the loop and the queue only."""

import threading
import time
from dataclasses import replace

import numpy as np

from demcal.calibration import SimulationOutcome
from demcal.curves import LabTest, TriaxialCurves
from demcal.executor import packing_indices
from demcal.labtests import BrazilianTest

STRAIN = np.linspace(0.0, 0.006, 60)


def analytic_curves(microparameters, confining_pressure_mpa, replicate=0):
    # Replicate packings scatter around the expected stiffness (0, −1, +1, −2, … %): a known spread.
    modulus_mpa = 500.0 * microparameters["em_gpa"] * (1.0 + 0.01 * (-1) ** replicate * ((replicate + 1) // 2))
    peak_strain = 0.001 + 0.0001 * microparameters["phi_b_deg"] + 0.00005 * confining_pressure_mpa
    stress = modulus_mpa * STRAIN * np.exp(-STRAIN / peak_strain)
    volumetric = 0.3 * STRAIN - 40.0 * STRAIN**2 * (1.0 + microparameters["t_mpa"] / 10.0)
    return TriaxialCurves(STRAIN.copy(), stress, volumetric)


def analytic_tensile_strength(microparameters, replicate=0):
    """The disc's strength follows the bond tensile strength, with a replicate scatter of ±2 %."""
    return 0.6 * microparameters["t_mpa"] * (1.0 + 0.02 * (-1) ** replicate * ((replicate + 1) // 2))


def analytic_disc(microparameters, replicate=0):
    return BrazilianTest(analytic_tensile_strength(microparameters, replicate))


SIMULATIONS = {"brazilian": analytic_disc}
"""The fake's simulations of their own, by name: (microparameters, replicate) to the model's specimen."""


class FakeSimulator:
    """A `demcal.calibration.Simulator` of analytic curves, run in the caller's thread."""

    max_parallel_simulations = 1

    def __init__(self, fail_when=lambda microparameters: None, bonds_intact=100, stream_every_points=6,
                 simulations=None):
        self.calls = []
        self.simulations = SIMULATIONS if simulations is None else simulations
        self.pressures = []
        """The σ3 each call simulated."""
        self.fail_when = fail_when
        self.bonds_intact = bonds_intact
        self.streamed_to_the_end = 0
        self.terminations = 0
        """How often `terminate_all` was called (it has no process to kill)."""
        # Yade streams every recorded point; the fake offers its curves so far to the stop rule every few points,
        # ending with all but the last one, where the bound is tightest and (measured: 38 of 120 evaluations either
        # way) the stops fall. Each offer costs the loop a bound per test: every 6th point costs a sixth of the
        # CPU. The bound at every prefix is tested on its own (tests/demcal/test_early_stopping.py).
        self.stream_every_points = stream_every_points

    def __call__(self, microparameters, pressures, replicates=1, simulations=(), stop_early=None):
        self.calls.append(dict(microparameters))
        self.pressures.append(list(pressures))
        failure = self.fail_when(microparameters)
        diagnostics = {"bonds_created": 100, "bonds_at_loading_start": self.bonds_intact}
        # One CPU second per recorded point, one per disc (or other simulation of its own): what early stopping
        # saves is countable.
        outcomes = [
            SimulationOutcome(p, None if failure else analytic_curves(microparameters, p, r), diagnostics, failure,
                              "log" if failure else "", replicate=r, cpu_seconds=float(len(STRAIN)))
            for p in pressures for r in packing_indices(replicates)
        ] + [
            SimulationOutcome(0.0, None if failure else self.simulations[name](microparameters, r),
                              diagnostics, failure, "log" if failure else "", replicate=r, simulation=name,
                              cpu_seconds=1.0)
            for name in simulations for r in packing_indices(replicates)
        ]
        if stop_early is None or failure:
            return outcomes
        # Streams every compression run in step, the discs finishing last, as Yade would.
        for points in sorted(range(len(STRAIN) - 1, 0, -self.stream_every_points)):
            partial = [replace(o, curves=None if o.simulation else _first_points(o.curves, points),
                               stopped_early=True, cpu_seconds=0.0 if o.simulation else float(points))
                       for o in outcomes]
            if stop_early(partial):
                return partial
        self.streamed_to_the_end += 1
        return outcomes

    def terminate_all(self):
        self.terminations += 1


def _first_points(curves, count):
    return TriaxialCurves(curves.axial_strain[:count], curves.deviatoric_stress_mpa[:count],
                          curves.volumetric_strain[:count])


def lab_tests(microparameters, pressures=(1.0, 5.0)):
    return [LabTest(p, analytic_curves(microparameters, p)) for p in pressures]


class ConcurrencyProbe(FakeSimulator):
    """The fake, slowed down, counting how many calls run at once."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.running = self.most_at_once = 0
        self.lock = threading.Lock()

    def __call__(self, *args, **kwargs):
        with self.lock:
            self.running += 1
            self.most_at_once = max(self.most_at_once, self.running)
        time.sleep(0.05)
        try:
            return super().__call__(*args, **kwargs)
        finally:
            with self.lock:
                self.running -= 1
