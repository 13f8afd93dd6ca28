"""The executors a worker may run its simulations with: kind → factory (`EXECUTORS`).

A factory takes the worker's settings once, at its start, and returns an `Executors`: what makes each job's
`demcal.executor.Simulator` for its sample and loading, a line for the log, and what to close at the worker's end.
The kind is `DEMCAL_EXECUTOR` (`Settings.executor_kind`). A new executor is one module with its simulator plus an
entry here (docs/extending.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from demcal.calibration import SimulatorUnavailable
from demcal.executor import Simulator
from demcal.presets import LoadingProtocol, SampleGeometry
from demcal.settings import Settings
from demcal.worker.simulator import YadeSimulator

MakeSimulator = Callable[[SampleGeometry, LoadingProtocol], Simulator]
"""(the job's sample, its loading) → the simulator of that job."""


@dataclass(frozen=True)
class Executors:
    """An executor kind, opened with the worker's settings."""

    make_simulator: MakeSimulator
    description: str
    """For the worker's log: where the simulations run and how many at once."""
    close: Callable[[], None] = lambda: None
    """Called once when the worker stops."""


def local_executors(settings: Settings) -> Executors:
    """Yade processes on this machine, `max_parallel_simulations` at once across the worker's jobs and runs."""
    return Executors(lambda sample, loading: YadeSimulator.from_settings(sample, settings, loading),
                     f"local Yade processes, {settings.max_parallel_simulations} at once")


def dask_executors(settings: Settings) -> Executors:
    """Every simulation a task of the Dask cluster at `dask_scheduler`; SimulatorUnavailable if it is unreachable."""
    if not settings.dask_scheduler:
        raise SimulatorUnavailable("the dask executor needs DEMCAL_DASK_SCHEDULER (tcp://HOST:PORT)")
    # distributed is imported only when a worker uses a cluster.
    from demcal.worker.dask_simulator import DaskSimulator, connect

    address = settings.dask_scheduler
    client = connect(address)
    return Executors(lambda sample, loading: DaskSimulator(sample, loading, address, client=client),
                     f"Dask scheduler {address} ({len(client.scheduler_info()['workers'])} workers)", client.close)


EXECUTORS: dict[str, Callable[[Settings], Executors]] = {
    "local": local_executors,
    "dask": dask_executors,
}


def open_executors(settings: Settings) -> Executors:
    """The executors of the kind the settings name; a ValueError that names an unknown kind and the known ones."""
    kind = settings.executor_kind()
    if kind not in EXECUTORS:
        raise ValueError(f"unknown executor {kind!r} (DEMCAL_EXECUTOR); known: {', '.join(EXECUTORS)}")
    return EXECUTORS[kind](settings)
