"""The executor: what runs an evaluation's simulations, as the calibration loop and the worker know it, and what
each of its runs returns (`SimulationOutcome`, in the order of `simulation_runs`).

Implementations: local Yade processes (worker/simulator.py, `YadeSimulator`), a Dask cluster
(worker/dask_simulator.py, `DaskSimulator`) and the tests' analytic fake (tests/fakes.py). The worker picks one by
kind from its registry (worker/executors.py); docs/extending.md shows how to add one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Mapping, Protocol, Sequence, runtime_checkable

from demcal.curves import TriaxialCurves
from demcal.labtests import SimulatedTest


@dataclass(frozen=True)
class SimulationOutcome:
    confining_pressure_mpa: float
    """0 for an unconfined test and for a simulation of its own."""
    curves: TriaxialCurves | SimulatedTest | None
    """A compression run's curves; the model's specimen of a simulation of its own (`SimulatedTest.read_output`)."""
    diagnostics: dict = field(default_factory=dict)
    failure: str | None = None
    log_tail: str = ""
    duration_s: float = 0.0
    replicate: int = 0
    """Which of the model's packings: replicate r runs on the sample's packing seed + r."""
    simulation: str | None = None
    """The simulation of its own this run is, by name (`SimulatedTest.simulation`: "brazilian", the disc); None for
    a compression test."""
    stopped_early: bool = False
    """Stopped before its end (or never started) because the evaluation could no longer matter: its curves, if
    any, are those recorded until then."""
    cpu_seconds: float | None = None
    """The simulation process's CPU time (user + system), where the simulator measures it."""

    @property
    def triaxial(self) -> TriaxialCurves:
        """The curves of a triaxial run that gave some."""
        if not isinstance(self.curves, TriaxialCurves):
            raise TypeError(f"not the curves of a triaxial run: {self.curves!r}")
        return self.curves

    @property
    def specimen(self) -> SimulatedTest:
        """The model's specimen of a run of a simulation of its own that gave one."""
        if not isinstance(self.curves, SimulatedTest):
            raise TypeError(f"not the result of a simulation of its own: {self.curves!r}")
        return self.curves


Replicates = int | Sequence[int]
"""Which of the model's packings a `Simulator` call runs on: how many, from the sample's own (0, 1, …, M − 1), or the
packings themselves by index (replicate r runs on the sample's packing seed + r)."""


def packing_indices(replicates: Replicates) -> tuple[int, ...]:
    """The replicates of a `Simulator` call, as packing indices."""
    return tuple(range(replicates)) if isinstance(replicates, int) else tuple(int(r) for r in replicates)


def simulation_runs(confining_pressures_mpa: Sequence[float], replicates: Replicates,
                    simulations: Sequence[str] = ()) -> list[tuple[float | str, int]]:
    """The (σ3, replicate) runs of one `Simulator` call, in the order its outcomes come back: every σ3's, then every
    simulation of its own's (by its name in place of σ3), each on every packing."""
    packings = packing_indices(replicates)
    runs: list[tuple[float | str, int]] = [
        (pressure, replicate) for pressure in confining_pressures_mpa for replicate in packings]
    return runs + [(simulation, replicate) for simulation in simulations for replicate in packings]


def simulations_of(simulated_tests: Sequence[SimulatedTest]) -> list[str]:
    """The simulations of their own that these tests ask for, once each, in the tests' order."""
    return list(dict.fromkeys(test.simulation for test in simulated_tests))


@dataclass(frozen=True)
class SimulationProgress:
    """One simulation running now, and how far its loading has gone: what a long run (hours at the lab's size)
    shows before its evaluation is stored."""

    test: str
    """"σ3 = 10 MPa", or the name of a simulation of its own ("brazilian")."""
    replicate: int
    elapsed_s: float
    axial_strain_percent: float | None
    """The last recorded point's axial strain; None before the loading's first point, and for a simulation that
    streams no points (the disc)."""
    strain_limit_percent: float | None
    """Where the loading ends (the sample's strain limit; it may end earlier, at the residual stage)."""


@runtime_checkable
class ReportsProgress(Protocol):
    """A `Simulator` that can say what it runs now (the local processes; not Dask's tasks)."""

    def in_flight(self) -> list[SimulationProgress]:
        """The simulations running at this moment (not those waiting for a process slot). Safe from any thread."""
        ...


class SimulatorUnavailable(RuntimeError):
    """What a simulator raises when it cannot run simulations now (its cluster is gone): not a failed simulation,
    so nothing is recorded and the calibration is left to be resumed."""


StopEarly = Callable[[list["SimulationOutcome"]], bool]
"""Told the outcomes of a call so far; True stops every run of the call."""


class Simulator(Protocol):
    """An executor of simulations. Safe to call from several threads at once (independent runs share one)."""

    def __call__(self, microparameters: Mapping[str, float], confining_pressures_mpa: Sequence[float],
                 replicates: Replicates = 1, simulations: Sequence[str] = (),
                 stop_early: StopEarly | None = None) -> list[SimulationOutcome]:
        """One outcome per σ3 and replicate, σ3 by σ3: [σ3₀ r0, σ3₀ r1, …, σ3₁ r0, …], then one per simulation of
        its own in `simulations` and replicate (the order of `simulation_runs`), each marked with its
        `simulation` and holding the model's specimen that its test type's `read_output` made of its output.
        `replicates` is a count (replicates 0 … M − 1) or the replicates themselves (`packing_indices`); replicate
        r runs on the sample's packing seed + r. `simulations` ("brazilian": the disc) is passed only
        when the problem has tests with a simulation of their own (`demcal.labtests.SimulatedTest`), so a
        simulator of compression tests alone may ignore it.

        A run that fails is an outcome with its `failure`, not an exception. When the executor cannot run
        simulations at all now (its cluster is gone) it raises `SimulatorUnavailable`: nothing is
        recorded and the calibration is left to be resumed.

        `stop_early` is passed only when the calibration may stop an evaluation early: a simulator that streams its
        curves calls it with the outcomes so far (running ones as `stopped_early` outcomes holding their partial
        curves, finished ones as they are) and, once it returns True, stops every run of the call and returns the
        partial outcomes, marked `stopped_early`. A simulator may ignore it."""
        ...

    def terminate_all(self) -> None:
        """Kill every simulation in flight, from any thread (a cancel request, the worker's shutdown): the calls
        running return soon after, their killed runs as failed outcomes. Calls made afterwards may fail at once."""
        ...

    @property
    def max_parallel_simulations(self) -> int:
        """How many simulations it runs at once, at least 1 (local: its process budget; Dask: the cluster's worker
        threads now). A call with more runs than this queues the rest; a batch method may size its rounds by it."""
        ...
