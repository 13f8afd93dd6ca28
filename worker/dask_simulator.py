"""Simulations as Dask tasks: each test × replicate of an evaluation runs on a Dask worker.

With `DEMCAL_DASK_SCHEDULER=tcp://HOST:PORT` the demcal worker hands every
simulation of an evaluation to that scheduler; without it, simulations stay
local subprocesses (`worker.simulator.YadeSimulator`). A Dask worker runs the
same `YadeSimulator` with its own machine's settings (its `DEMCAL_WORK_DIR`,
`DEMCAL_PACKING_CACHE_DIR`, Yade interpreter, niceness): nothing is shared on
disk with the demcal worker, and each packing is built once per machine under
the key of its geometry and seed (`yade_scripts/triaxial.py`'s content-addressed
cache), so every machine builds the same packing.

- A Dask worker that dies during a simulation: the scheduler runs the task again
  elsewhere (Dask's `allowed-failures`), and the evaluation completes.
- The scheduler lost: Dask cancels the call's futures, the call raises
  `SimulatorUnavailable`, and the demcal worker gives the calibration back
  (its lease released, nothing marked failed) and stops; a later worker
  resumes it by replay.
- Shutdown or cancel: `terminate_all` sets a Dask `Event` that every task of the
  call watches; a task that sees it kills its Yade process.

Early stopping needs each simulation's stream in the demcal worker, which Dask
does not carry here: a `DaskSimulator` ignores `stop_early`, and its evaluations
run to their end.
"""

from __future__ import annotations

import socket
import threading
import uuid
from concurrent.futures import CancelledError
from dataclasses import asdict, replace
from typing import Mapping, Sequence

from distributed import Client, Event, get_client, get_worker

from demcal.calibration import SimulationOutcome, SimulatorUnavailable, simulation_runs
from demcal.executor import Replicates, StopEarly
from demcal.presets import LoadingProtocol, SampleGeometry
from demcal.settings import get_settings
from demcal.worker.simulator import YadeSimulator

CONNECT_TIMEOUT_S = 10.0
STOP_POLL_S = 1.0


def simulate_on_dask_worker(microparameters: dict[str, float], test: float | str, replicate: int,
                            sample: dict, protocol: dict, stop_event: str) -> SimulationOutcome:
    """A Dask task: one test (a σ3, or a simulation of its own by name) on this machine, with this machine's
    settings and simulations (`demcal.worker.simulations.SIMULATIONS`); killed when `stop_event` is set."""
    settings = get_settings()
    simulator = YadeSimulator.from_settings(SampleGeometry(**sample), settings, LoadingProtocol(**protocol))
    done = threading.Event()
    # Made here, in the task's thread, where Dask knows the worker and its client: a thread of our own has
    # neither, and an Event made there fails (silently, in that thread).
    event = Event(stop_event, client=get_client())

    def watch() -> None:
        while not done.is_set():
            if event.wait(STOP_POLL_S):
                simulator.terminate_all()
                return

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        outcome = simulator.run_test(microparameters, test, replicate)
    finally:
        done.set()
    # Where it ran, for operators (and the Docker smoke test): the Dask worker's name and its machine.
    return replace(outcome, diagnostics={**outcome.diagnostics, "dask_worker": get_worker().name,
                                         "host": socket.gethostname()})


class DaskSimulator:
    """A `demcal.executor.Simulator` whose runs are tasks of a Dask cluster."""

    def __init__(self, sample: SampleGeometry, protocol: LoadingProtocol, scheduler_address: str,
                 client: Client | None = None):
        self.sample, self.protocol = sample, protocol
        self.scheduler_address = scheduler_address
        self.client = client or connect(scheduler_address)
        self._stop_events: set[str] = set()
        self._lock = threading.Lock()

    def __call__(self, microparameters: Mapping[str, float], confining_pressures_mpa: Sequence[float],
                 replicates: Replicates = 1, simulations: Sequence[str] = (),
                 stop_early: StopEarly | None = None) -> list[SimulationOutcome]:
        runs = simulation_runs(confining_pressures_mpa, replicates, simulations)
        stop_event = f"demcal-stop-{uuid.uuid4().hex}"
        with self._lock:
            self._stop_events.add(stop_event)
        try:
            futures = [self.client.submit(simulate_on_dask_worker, dict(microparameters), test, replicate,
                                          asdict(self.sample), asdict(self.protocol), stop_event, pure=False,
                                          key=f"simulation-{uuid.uuid4().hex}")
                       for test, replicate in runs]
            try:
                return list(self.client.gather(futures))
            except (OSError, TimeoutError, CancelledError) as error:
                # A lost scheduler cancels every future ("scheduler-connection-lost"); demcal never cancels its own.
                raise SimulatorUnavailable(f"Dask scheduler {self.scheduler_address} lost: {error}") from error
        finally:
            with self._lock:
                self._stop_events.discard(stop_event)

    @property
    def max_parallel_simulations(self) -> int:
        """The cluster's worker threads now, asked of the scheduler (a task runs one simulation per thread); 1
        before any worker joins, when the tasks wait for one."""
        try:
            threads = sum(self.client.nthreads().values())
        except (OSError, TimeoutError) as error:
            raise SimulatorUnavailable(f"Dask scheduler {self.scheduler_address} lost: {error}") from error
        return max(1, threads)

    def terminate_all(self) -> None:
        """Kill every simulation in flight (worker shutdown)."""
        with self._lock:
            events = list(self._stop_events)
        for name in events:
            try:
                Event(name, client=self.client).set()
            except (OSError, TimeoutError):
                pass  # the scheduler is gone: so are the tasks it would reach


def connect(scheduler_address: str) -> Client:
    """A client of the scheduler, or an error that names the address."""
    try:
        return Client(scheduler_address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError) as error:
        raise SimulatorUnavailable(f"cannot reach the Dask scheduler at {scheduler_address} "
                                   f"(DEMCAL_DASK_SCHEDULER): {error}") from error
