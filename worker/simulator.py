"""Yade simulations as subprocesses, one per run (a compression test at σ3, a simulation of its own such as the
Brazilian disc: `worker/simulations.py`), several at once."""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Mapping, Sequence

from demcal.calibration import SimulationOutcome, simulation_runs
from demcal.curves import TriaxialCurves
from demcal.executor import Replicates, SimulationProgress, StopEarly
from demcal.labtests import SimulatedTest
from demcal.presets import LoadingProtocol, SampleGeometry
from demcal.settings import Settings
from demcal.worker.simulations import BRAZILIAN_SCRIPT as BRAZILIAN_SCRIPT
from demcal.worker.simulations import SIMULATIONS, TRIAXIAL_SCRIPT, Simulation, simulation_input
from demcal.worker.simulations import brazilian_input as brazilian_input

LOG_TAIL_CHARS = 4000
# yade_scripts/triaxial.py prints each recorded point on a stdout line that starts with this.
STREAM_PREFIX = "demcal-point "


# The launch prefix of every Yade run, so that nothing runs in the child between fork and exec (Python's
# `preexec_fn` is unsafe in a threaded program): `nice` lowers its CPU priority below the API's and the
# worker's, `setpriv --pdeathsig KILL` (util-linux) has the kernel kill it when the worker thread that
# started it dies, even by SIGKILL.
def launcher(niceness: int) -> tuple[str, ...]:
    return ("nice", "-n", str(niceness), "setpriv", "--pdeathsig", "KILL", "--")


def _exit_description(returncode: int) -> str:
    if returncode < 0:
        return f"Yade was killed by {signal.Signals(-returncode).name}"
    return f"Yade exited with code {returncode}"


@dataclass(eq=False)
class _Running:
    """A simulation of `YadeSimulator` running now (`YadeSimulator.in_flight`), one per process, told apart by
    identity."""

    test: str
    replicate: int
    started: float
    compression: bool
    """A compression test, whose loading ends at the protocol's strain limit (not the disc)."""
    axial_strain: float | None = None
    """The last streamed point's, as a fraction."""


class YadeSimulator:
    """A `demcal.executor.Simulator` running real Yade, with no listening socket.

    Each run is `yade_scripts/triaxial.py` (or its simulation's script, from
    `simulations`) in Debian's Python, which imports Yade as a module (the
    `yade` launcher would open two servers).
    """

    def __init__(
        self,
        sample: SampleGeometry,
        protocol: LoadingProtocol = LoadingProtocol(),
        *,
        simulations: Mapping[str, Simulation] = SIMULATIONS,
        yade_python: str = "/usr/bin/python3",
        work_dir: Path = Path("var/work"),
        packing_cache_dir: Path = Path("var/packings"),
        max_parallel: int = 2,
        timeout_s: float = 3600.0,
        script: Path = TRIAXIAL_SCRIPT,
        niceness: int = Settings.model_fields["simulation_niceness"].default,
        checkpoint_sphere_iterations: float = Settings.model_fields["simulation_checkpoint_sphere_iterations"].default,
    ):
        self.sample = sample
        self.protocol = protocol
        self.simulations = simulations
        """The simulations of their own it can run, by name."""
        self.yade_python = yade_python
        self.work_dir = Path(work_dir).resolve()
        self.packing_cache_dir = Path(packing_cache_dir).resolve()
        self.timeout_s = timeout_s
        self.script = script
        self.niceness = niceness
        self.checkpoint_sphere_iterations = checkpoint_sphere_iterations
        self.max_parallel_simulations = max_parallel
        """Yade processes at once, whatever the callers: concurrent runs of a calibration share the budget."""
        self._slots = threading.BoundedSemaphore(max_parallel)
        self._running: set[subprocess.Popen] = set()
        self._terminated = False
        self._lock = threading.Lock()
        self._in_flight: set[_Running] = set()

    @classmethod
    def from_settings(
        cls, sample: SampleGeometry, settings: Settings, protocol: LoadingProtocol = LoadingProtocol(),
        simulations: Mapping[str, Simulation] = SIMULATIONS,
    ) -> "YadeSimulator":
        """The simulator the worker's settings describe (interpreter, folders, process budget, timeout)."""
        return cls(sample, protocol, simulations=simulations, yade_python=settings.yade_python,
                   work_dir=settings.work_dir,
                   packing_cache_dir=settings.packing_cache_dir, max_parallel=settings.max_parallel_simulations,
                   timeout_s=settings.simulation_timeout_s, niceness=settings.simulation_niceness,
                   checkpoint_sphere_iterations=settings.simulation_checkpoint_sphere_iterations)

    def __call__(self, microparameters: Mapping[str, float], confining_pressures_mpa: Sequence[float],
                 replicates: Replicates = 1, simulations: Sequence[str] = (),
                 stop_early: StopEarly | None = None) -> list[SimulationOutcome]:
        runs = simulation_runs(confining_pressures_mpa, replicates, simulations)
        watch = _CallWatch(runs, stop_early) if stop_early is not None else None
        with ThreadPoolExecutor(max_workers=len(runs)) as pool:
            return list(pool.map(lambda i: self.run_test(microparameters, *runs[i], watch=watch, run=i),
                                 range(len(runs))))

    def in_flight(self) -> list[SimulationProgress]:
        now = time.monotonic()
        with self._lock:
            running = list(self._in_flight)
        return [SimulationProgress(r.test, r.replicate, now - r.started,
                                   None if r.axial_strain is None else 100.0 * r.axial_strain,
                                   100.0 * self.protocol.max_axial_strain if r.compression else None)
                for r in running]

    def terminate_all(self) -> None:
        """Kill every Yade run in flight (worker shutdown)."""
        with self._lock:
            self._terminated = True
            for process in self._running:
                _kill_group(process)

    def run_test(self, microparameters: Mapping[str, float], test: float | str,
                 replicate: int = 0, watch: "_CallWatch | None" = None, run: int = 0) -> SimulationOutcome:
        """One test on replicate packing `replicate` (the sample's packing seed + replicate): a compression one at
        σ3 `test`, or the simulation of its own that `test` names ("brazilian": the disc). With `watch`, it is run
        `run` of a call that may stop early."""
        outcome = self._run_test(microparameters, test, replicate, watch, run)
        if watch is not None:
            watch.finished(run, outcome)
        return outcome

    def _run_test(self, microparameters: Mapping[str, float], test: float | str,
                  replicate: int, watch: "_CallWatch | None", run: int) -> SimulationOutcome:
        started = time.monotonic()
        name = test if isinstance(test, str) else None
        if name is not None and name not in self.simulations:
            return SimulationOutcome(0.0, None, failure=f"no simulation {name!r} on this worker (it runs: "
                                     f"{', '.join(self.simulations) or 'none'})", simulation=name, replicate=replicate)
        own = None if name is None else self.simulations[name]
        pressure = 0.0 if isinstance(test, str) else test
        sample = replace(self.sample, packing_seed=self.sample.packing_seed + replicate)
        self.work_dir.mkdir(parents=True, exist_ok=True)
        (self.packing_cache_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
        prefix = f"sigma3-{pressure:g}MPa-" if name is None else f"{name}-"
        run_dir = Path(tempfile.mkdtemp(prefix=prefix, dir=self.work_dir))
        try:
            input_path, output_path, log_path = run_dir / "input.json", run_dir / "output.json", run_dir / "yade.log"
            document = simulation_input(microparameters, pressure, sample, self.protocol, self.packing_cache_dir) \
                if own is None else own.input(microparameters, sample, self.protocol, self.packing_cache_dir)
            checkpoint = self.checkpoint_path(document, name or "triaxial")
            document["checkpoint"] = {"path": str(checkpoint),
                                      "every_sphere_iterations": self.checkpoint_sphere_iterations}
            input_path.write_text(json.dumps(document))
            with self._slots:
                if watch is not None and watch.stopped.is_set():
                    return SimulationOutcome(pressure, None, simulation=name, replicate=replicate,
                                             stopped_early=True, cpu_seconds=0.0)
                running = _Running(name or f"σ3 = {pressure:g} MPa", replicate, time.monotonic(), name is None)
                with self._lock:
                    self._in_flight.add(running)

                def on_point(point: list[float]) -> None:
                    running.axial_strain = point[0]  # [axial strain, σd, εv, lateral strain]
                    if watch is not None:
                        watch.point(run, point)

                try:
                    failure, cpu_seconds = self._run_process(
                        self.script if own is None else own.script, input_path, output_path, log_path,
                        on_point=on_point,
                        on_start=None if watch is None else lambda process: watch.started(run, process))
                finally:
                    with self._lock:
                        self._in_flight.discard(running)
            log_tail = log_path.read_text(errors="replace")[-LOG_TAIL_CHARS:]
            if failure is not None and not self._terminated:
                # Stopped early, timed out or failed: asked again, it starts afresh. Only a run cut by the worker's
                # end keeps its save (the script clears it on success).
                _remove_checkpoint(checkpoint)
            if watch is not None and watch.stopped.is_set() and failure is not None:
                return SimulationOutcome(pressure, watch.partial_curves(run), simulation=name,
                                         replicate=replicate, stopped_early=True, cpu_seconds=cpu_seconds,
                                         duration_s=time.monotonic() - started)
            if failure is None:
                outcome = _read_output(output_path, pressure, name, own)
            else:
                last_lines = [line for line in log_tail.splitlines() if line.strip()][-1:]
                outcome = SimulationOutcome(pressure, None, failure=": ".join([failure, *last_lines]),
                                            simulation=name)
            log_tail = log_tail if outcome.failure else ""
            return replace(outcome, log_tail=log_tail, duration_s=time.monotonic() - started, replicate=replicate,
                           cpu_seconds=cpu_seconds)
        finally:
            shutil.rmtree(run_dir, ignore_errors=True)

    def checkpoint_path(self, document: Mapping, kind: str) -> Path:
        """Where the run of this input saves its state: the same input (its packing folder aside) finds the same
        save, on any worker that shares the packing folder."""
        key = hashlib.sha256(json.dumps({k: v for k, v in document.items() if k != "packing_cache_dir"},
                                        sort_keys=True).encode()).hexdigest()[:24]
        return self.packing_cache_dir / "checkpoints" / f"{kind}-{key}"

    def _run_process(self, script: Path, input_path: Path, output_path: Path, log_path: Path,
                     on_point: Callable[[list[float]], None] | None = None,
                     on_start: Callable[[subprocess.Popen], None] | None = None) -> tuple[str | None, float | None]:
        """(failure or None, the process's CPU seconds). Its stdout is read line by line: streamed points go to
        `on_point`, the rest to the log with its stderr."""
        environment = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
        # Debian's interpreter must not pick up the service's virtual environment.
        for name in ("VIRTUAL_ENV", "PYTHONHOME", "PYTHONPATH"):
            environment.pop(name, None)
        with open(log_path, "ab", buffering=0) as log:
            with self._lock:
                if self._terminated:
                    return "not started: the worker is shutting down", None
                process = subprocess.Popen(
                    [*launcher(self.niceness), self.yade_python, str(script), str(input_path), str(output_path)],
                    stdout=subprocess.PIPE, stderr=log, stdin=subprocess.DEVNULL,
                    env=environment, start_new_session=True,
                )
                self._running.add(process)
            if on_start is not None:
                on_start(process)
            timed_out = threading.Event()

            def time_out() -> None:
                timed_out.set()
                _kill_group(process)

            timer = threading.Timer(self.timeout_s, time_out)
            timer.start()
            assert process.stdout is not None
            try:
                for line in process.stdout:
                    if line.startswith(STREAM_PREFIX.encode()):
                        if on_point is not None:
                            on_point(json.loads(line[len(STREAM_PREFIX):]))
                    else:
                        log.write(line)
            except BaseException:
                _kill_group(process)  # Yade must not outlive its reader
                raise
            finally:
                process.stdout.close()
                # wait4, not Popen.wait: the child's CPU time comes with its exit status.
                _, status, usage = os.wait4(process.pid, 0)
                process.returncode = os.waitstatus_to_exitcode(status)
                timer.cancel()
                timer.join()
                with self._lock:
                    self._running.discard(process)
        cpu_seconds = usage.ru_utime + usage.ru_stime
        if timed_out.is_set():
            return f"simulation timed out after {self.timeout_s:g} s", cpu_seconds
        if process.returncode != 0:
            return _exit_description(process.returncode), cpu_seconds
        if not output_path.exists():
            return "Yade exited without writing its output", cpu_seconds
        return None, cpu_seconds


class _CallWatch:
    """One simulator call that may stop early: its runs' curves so far, and the stop once `stop_early` says so."""

    def __init__(self, runs: list[tuple[float | str, int]], stop_early: StopEarly):
        self.runs = runs
        self.stop_early = stop_early
        self.stopped = threading.Event()
        self._points: dict[int, list[list[float]]] = {i: [] for i in range(len(runs))}
        self._finished: dict[int, SimulationOutcome] = {}
        self._processes: dict[int, subprocess.Popen] = {}
        self._lock = threading.Lock()

    def started(self, run: int, process: subprocess.Popen) -> None:
        with self._lock:
            self._processes[run] = process
            if self.stopped.is_set():
                _kill_group(process)

    def point(self, run: int, point: list[float]) -> None:
        with self._lock:
            self._points[run].append(point)
            self._check()

    def finished(self, run: int, outcome: SimulationOutcome) -> None:
        with self._lock:
            self._finished[run] = outcome
            self._check()

    def partial_curves(self, run: int) -> TriaxialCurves | None:
        points = self._points[run]
        if not points:
            return None
        axial, deviatoric, volumetric, _ = zip(*points, strict=True)
        return TriaxialCurves.from_lists(axial, deviatoric, volumetric)

    def _check(self) -> None:
        if self.stopped.is_set():
            return
        so_far = [self._finished.get(i) or SimulationOutcome(
            0.0 if isinstance(test, str) else test, None if isinstance(test, str) else self.partial_curves(i),
            replicate=replicate, simulation=test if isinstance(test, str) else None, stopped_early=True)
            for i, (test, replicate) in enumerate(self.runs)]
        if self.stop_early(so_far):
            self.stopped.set()
            for run, process in self._processes.items():
                if run not in self._finished:
                    _kill_group(process)


def _remove_checkpoint(path: Path) -> None:
    """Its saves; not its lock file, on which another run of the same input may be waiting."""
    for saved in path.parent.glob(f"{path.name}.*"):
        if saved.suffix != ".lock":
            saved.unlink(missing_ok=True)


def _kill_group(process: subprocess.Popen) -> None:
    if process.returncode is not None:
        return  # reaped: its process group id may belong to another process by now
    try:
        os.killpg(process.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def _read_output(path: Path, confining_pressure_mpa: float, name: str | None = None,
                 simulation: Simulation | None = None) -> SimulationOutcome:
    """A compression run's curves, or the specimen of simulation `name`, from its output file."""
    try:
        document = json.loads(path.read_text(), parse_constant=lambda name: math.nan)
        curves: TriaxialCurves | SimulatedTest
        if simulation is not None:
            curves = simulation.read(document)
        else:
            curves = TriaxialCurves.from_lists(
                document["axial_strain"], document["deviatoric_stress_mpa"], document["volumetric_strain"]
            )
        diagnostics = document.get("diagnostics", {})
    except (ValueError, KeyError, TypeError) as error:
        return SimulationOutcome(confining_pressure_mpa, None, failure=f"unreadable simulation output: {error}",
                                 simulation=name)
    return SimulationOutcome(confining_pressure_mpa, curves, diagnostics, simulation=name)
