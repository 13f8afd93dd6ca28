"""The executor: what runs an evaluation's simulations, as the calibration loop and the worker know it.

Implementations: local Yade processes (worker/simulator.py, `YadeSimulator`), a Dask cluster
(worker/dask_simulator.py, `DaskSimulator`) and the tests' analytic fake (tests/fakes.py). The worker picks one by
kind from its registry (worker/executors.py); docs/extending.md shows how to add one.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable, Mapping, Protocol, Sequence

if TYPE_CHECKING:
    from demcal.calibration import SimulationOutcome

StopEarly = Callable[[list["SimulationOutcome"]], bool]
"""Told the outcomes of a call so far; True stops every run of the call."""


class Simulator(Protocol):
    """An executor of simulations. Safe to call from several threads at once (independent runs share one)."""

    def __call__(self, microparameters: Mapping[str, float], confining_pressures_mpa: Sequence[float],
                 replicates: int = 1, brazilian: bool = False,
                 stop_early: StopEarly | None = None) -> list[SimulationOutcome]:
        """One outcome per σ3 and replicate, σ3 by σ3: [σ3₀ r0, σ3₀ r1, …, σ3₁ r0, …], then with `brazilian` one
        Brazilian disc outcome per replicate (the order of `demcal.calibration.simulation_runs`). Replicate r runs
        on the sample's packing seed + r. `brazilian` is passed only when the problem has Brazilian tests, so a
        simulator of triaxials alone may ignore it.

        A run that fails is an outcome with its `failure`, not an exception. When the executor cannot run
        simulations at all now (its cluster is gone) it raises `demcal.calibration.SimulatorUnavailable`: nothing is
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
