"""Benchmark simulations kept on disk, addressed by their content.

A benchmark that is interrupted and run again simulates only what is missing:
each Yade run is stored under the SHA-256 of its input (microparameters, σ3
or the Brazilian disc, sample with its packing seed, loading protocol), so the
same run is never made twice, across sessions and across benchmarks.
"""

from __future__ import annotations

import hashlib
import json
import math
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Mapping, Sequence

from demcal.calibration import SimulationOutcome, simulation_runs
from demcal.curves import TriaxialCurves
from demcal.labtests import BrazilianTest
from demcal.presets import BrazilianProtocol, LoadingProtocol, SampleGeometry
from demcal.settings import Settings, get_settings
from demcal.worker.simulations import brazilian_simulation
from demcal.worker.simulator import YadeSimulator, brazilian_input, simulation_input

NOT_THE_SIMULATIONS_OWN = ("Yade was killed", "simulation timed out", "not started")


class CachedSimulations:
    """Runs are (microparameters, σ3, packing seed); σ3 None is the Brazilian disc."""

    def __init__(self, directory: Path, sample: SampleGeometry, protocol: LoadingProtocol = LoadingProtocol(),
                 settings: Settings | None = None, parallel: int | None = None,
                 brazilian_protocol: BrazilianProtocol = BrazilianProtocol()):
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.sample, self.protocol, self.brazilian_protocol = sample, protocol, brazilian_protocol
        self.settings = settings or get_settings()
        self.parallel = parallel or self.settings.max_parallel_simulations
        self._simulators: dict[int, YadeSimulator] = {}
        # One budget for every caller: benchmarks run several calibrations side by side.
        self._slots = threading.BoundedSemaphore(self.parallel)
        self._lock = threading.Lock()
        self._in_flight: dict[Path, threading.Lock] = {}

    def _simulator(self, packing_seed: int) -> YadeSimulator:
        with self._lock:
            if packing_seed not in self._simulators:
                # `_slots` is the process budget; each simulator may use all of it.
                self._simulators[packing_seed] = YadeSimulator(
                    replace(self.sample, packing_seed=packing_seed), self.protocol,
                    simulations={BrazilianTest.simulation: brazilian_simulation(self.brazilian_protocol)},
                    yade_python=self.settings.yade_python,
                    work_dir=self.settings.work_dir,
                    packing_cache_dir=self.settings.packing_cache_dir, max_parallel=self.parallel,
                    timeout_s=self.settings.simulation_timeout_s,
                    checkpoint_sphere_iterations=self.settings.simulation_checkpoint_sphere_iterations)
            return self._simulators[packing_seed]

    def path(self, microparameters: Mapping[str, float], confining_pressure_mpa: float | None,
             packing_seed: int) -> Path:
        sample = replace(self.sample, packing_seed=packing_seed)
        if confining_pressure_mpa is None:
            document = brazilian_input(microparameters, sample, self.protocol, self.brazilian_protocol, Path("."))
            document["test"] = "brazilian"
        else:
            document = simulation_input(microparameters, confining_pressure_mpa, sample, self.protocol, Path("."))
        del document["packing_cache_dir"]
        key = hashlib.sha256(json.dumps(document, sort_keys=True).encode()).hexdigest()[:32]
        return self.directory / f"{key}.json"

    def run(self, microparameters: Mapping[str, float], confining_pressure_mpa: float | None, packing_seed: int,
            replicate: int = 0) -> SimulationOutcome:
        path = self.path(microparameters, confining_pressure_mpa, packing_seed)
        brazilian = confining_pressure_mpa is None
        pressure = 0.0 if brazilian else confining_pressure_mpa
        # Calibrations side by side often ask for the same run at once (their searches start alike): one simulates it.
        with self._lock:
            in_flight = self._in_flight.setdefault(path, threading.Lock())
        with in_flight:
            if path.exists():
                return self._load(path, pressure, brazilian, replicate)
            with self._slots:
                outcome = self._simulator(packing_seed).run_test(
                    microparameters, BrazilianTest.simulation if brazilian else pressure)
            self._store(path, outcome, packing_seed)
            return replace(outcome, replicate=replicate)

    @staticmethod
    def _load(path: Path, pressure: float, brazilian: bool, replicate: int) -> SimulationOutcome:
        stored = json.loads(path.read_text(), parse_constant=lambda name: math.nan)
        curves = None if not stored["curves"] else \
            BrazilianTest.from_dict(stored["curves"]) if brazilian else TriaxialCurves.from_lists(**stored["curves"])
        # Runs cached before the worker measured CPU carry the script's own measure (its process time).
        cpu_seconds = stored.get("cpu_seconds", stored["diagnostics"].get("cpu_seconds"))
        return SimulationOutcome(pressure, curves, stored["diagnostics"], stored["failure"],
                                 duration_s=stored["duration_s"], replicate=replicate,
                                 simulation=BrazilianTest.simulation if brazilian else None,
                                 cpu_seconds=cpu_seconds)

    @staticmethod
    def _store(path: Path, outcome: SimulationOutcome, packing_seed: int) -> None:
        if outcome.stopped_early or (outcome.failure and outcome.failure.startswith(NOT_THE_SIMULATIONS_OWN)):
            # Stopped, killed from outside or out of time: not the simulation's own end, so not kept.
            return
        stored = {"curves": None if outcome.curves is None else
                  outcome.curves.to_dict() if isinstance(outcome.curves, BrazilianTest) else outcome.curves.to_lists(),
                  "diagnostics": outcome.diagnostics, "failure": outcome.failure,
                  "duration_s": outcome.duration_s, "cpu_seconds": outcome.cpu_seconds, "packing_seed": packing_seed}
        temporary = path.with_suffix(f".{threading.get_ident()}.tmp")
        temporary.write_text(json.dumps(stored))
        temporary.replace(path)

    def run_many(self, runs: Sequence[tuple[Mapping[str, float], float | None, int]]) -> list[SimulationOutcome]:
        """(microparameters, σ3 or None for the Brazilian disc, packing seed) each, within the process budget."""
        with ThreadPoolExecutor(max_workers=max(len(runs), 1)) as pool:
            return list(pool.map(lambda run: self.run(*run), runs))

    def simulator(self, first_packing_seed: int):
        """A `demcal.calibration.Simulator` whose replicate r runs on packing seed first_packing_seed + r.

        With `stop_early` (one packing) a call that is not all in the cache runs for real, streaming, and may stop
        early; what runs to its end is cached."""
        def simulate(microparameters, confining_pressures_mpa, replicates=1, simulations=(), stop_early=None):
            # The cache's runs name the disc σ3 None.
            runs = [(None if isinstance(p, str) else p, r)
                    for p, r in simulation_runs(confining_pressures_mpa, replicates, simulations)]
            paths = [self.path(microparameters, p, first_packing_seed + r) for p, r in runs]
            if stop_early is not None and replicates == 1 and not all(path.exists() for path in paths):
                outcomes = self._simulator(first_packing_seed)(microparameters, confining_pressures_mpa, 1,
                                                               simulations, stop_early=stop_early)
                for path, outcome in zip(paths, outcomes, strict=True):
                    if not path.exists():
                        self._store(path, outcome, first_packing_seed)
                return outcomes
            with ThreadPoolExecutor(max_workers=len(runs)) as pool:
                return list(pool.map(lambda run: self.run(microparameters, run[0], first_packing_seed + run[1],
                                                          run[1]), runs))
        return simulate
