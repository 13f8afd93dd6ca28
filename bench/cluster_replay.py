"""A paper-size calibration replayed on N cores: a discrete-event simulation of its rounds from measured inputs.

    .venv/bin/python bench/cluster_replay.py                      # the table: GSA, TPE, bayesian × N = 2, 16, 64, 256
    .venv/bin/python bench/cluster_replay.py --measure-scheduler  # Dask's per-task latency on loopback (seconds)

No Yade runs. The calibration is the thesis's problem at the paper preset (44.3 × 88.6 mm, about 41,600 spheres):
(φb, t, Em) free, triaxials at σ3 = 1, 5 and 10 MPa, a UCS test and a Brazilian disc, each on M = 2 packings
(`sample.replicates = 2`): 10 simulations a point, one Dask task each, on single-threaded cores.

- A round is what `demcal.calibration.calibrate` submits at once: one point for GSA and TPE, q for the bayesian
  method (q = the cluster's cores over the 10 simulations of a point, as the worker sizes it). A round starts when
  the one before it has ended: the optimizer needs its results.
- Inside a round the tasks go to the first free core in submission order (Dask's FIFO for tasks of one priority;
  demcal submits a point's σ3 in the lab tests' order, replicates within, then the discs).
- Each task holds its core for the scheduler's latency, the Yade process's start, the wait for (or the build of)
  its packing, then its simulation. A packing is built once on the cluster (the shared cache of
  docs/deployment.md): the first task that needs it builds it, the others that need it wait on its lock.

Durations are the cost law's (`demcal.cost.simulation_core_seconds`), and again with the measured spread (the mean
of `--spread-seeds` seeded replays, 20 by default): every point's durations scaled by a lognormal factor of the
coefficient of variation measured between a GSA search's points, every simulation's by the one measured between
packings. The measured and the assumed inputs are named in
`measured_inputs` and in docs/scale.md. Results: docs/data/cluster_replay.json.
"""

from __future__ import annotations

import argparse
import heapq
import json
import math
import statistics
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.paper_run import stored_runs as paper_runs  # noqa: E402
from demcal.bayes import BayesianSettings  # noqa: E402
from demcal.cost import simulation_core_seconds  # noqa: E402
from demcal.presets import SAMPLE_PRESETS, BrazilianProtocol  # noqa: E402

DATA = ROOT / "docs" / "data"
RESULTS = DATA / "cluster_replay.json"
SCHEDULER_RESULTS = DATA / "dask_scheduler_latency.json"


# ------------------------------------------------------------------------------------------------ the replay
@dataclass(frozen=True)
class Simulation:
    duration_core_seconds: float
    """The simulation's own time on one core, its packing already built."""
    packing: str | None = None
    """The packing it runs on (geometry and seed); None: none to build or wait for."""


@dataclass(frozen=True)
class Overheads:
    startup_seconds: float = 0.0
    """Per task: the Yade process's start and the hand-over of its files."""
    scheduler_seconds: float = 0.0
    """Per task: the scheduler's dispatch and the result's way back."""
    packing_build_seconds: Mapping[str, float] = field(default_factory=dict)
    """Per packing: its build, paid once by the first task that needs it (0 where not named)."""
    round_seconds: float = 0.0
    """Per round: the optimizer's own time between one round's last result and the next round's submission."""
    node_cores: int | None = None
    """None: one packing cache for the whole cluster; k: each node of k cores (cores 0..k-1, k..2k-1, ...) has its
    own, and builds each packing it needs once."""


@dataclass(frozen=True)
class Replay:
    """Where the N × wall core-seconds went; they add up to `cores` × `wall_seconds`."""

    cores: int
    rounds: int
    tasks: int
    wall_seconds: float
    useful_core_seconds: float
    """The simulations' own durations."""
    task_overhead_core_seconds: float
    """Startup and scheduler latency."""
    packing_core_seconds: float
    """Packing builds and the waits for them."""
    optimizer_core_seconds: float
    """Every core idle while the optimizer works between rounds."""
    unused_core_seconds: float
    """Cores that got no task in a round (the round is narrower than the cluster)."""
    tail_core_seconds: float
    """Cores done with their tasks, waiting for the round's last one (the slowest test, stragglers)."""

    @property
    def efficiency(self) -> float:
        """Useful core-seconds over N × wall."""
        return self.useful_core_seconds / (self.cores * self.wall_seconds) if self.wall_seconds else 1.0

    @property
    def wall_hours(self) -> float:
        return self.wall_seconds / 3600


def replay(rounds: Sequence[Sequence[Simulation]], cores: int, overheads: Overheads = Overheads(),
           longest_first: bool = False) -> Replay:
    """The wall time of `rounds` run one after the other on `cores` single-threaded cores.

    Contract: a round's simulations are list-scheduled, each to the core that is free first (the lowest-numbered
    among ties), in submission order or, with `longest_first`, longest duration first; a round ends when its last
    simulation ends, and the next starts `overheads.round_seconds` later. A task holds its core from its start
    for scheduler_seconds + startup_seconds, then for its packing: the first task to need a packing builds it
    (packing_build_seconds), a later one that starts before the build is done waits for it, one that starts after
    pays nothing; then for its duration. A packing is built once per replay (once per node with
    `overheads.node_cores`), whatever round needs it first."""
    if cores < 1:
        raise ValueError("at least one core")
    ready_at: dict[tuple[str, int], float] = {}
    now = useful = task_overhead = packing = optimizer = unused = tail = 0.0
    tasks = 0
    for index, simulations in enumerate(rounds):
        if index:
            now += overheads.round_seconds
            optimizer += cores * overheads.round_seconds
        order = sorted(simulations, key=lambda s: -s.duration_core_seconds) if longest_first else simulations
        free = [(now, core) for core in range(cores)]  # a heap of (free at, core): the first free core first
        used: set[int] = set()
        end = now
        for simulation in order:
            start, core = heapq.heappop(free)
            t = start + overheads.scheduler_seconds + overheads.startup_seconds
            if simulation.packing is not None:
                key = (simulation.packing, core // overheads.node_cores if overheads.node_cores else 0)
                if key not in ready_at:
                    ready_at[key] = t + overheads.packing_build_seconds.get(simulation.packing, 0.0)
                packing += max(ready_at[key], t) - t
                t = max(ready_at[key], t)
            finish = t + simulation.duration_core_seconds
            heapq.heappush(free, (finish, core))
            used.add(core)
            end = max(end, finish)
        round_wall = end - now
        tasks += len(simulations)
        useful += sum(s.duration_core_seconds for s in simulations)
        task_overhead += len(simulations) * (overheads.scheduler_seconds + overheads.startup_seconds)
        unused += (cores - len(used)) * round_wall
        now = end
    # What is left of N × wall: the used cores' idle time after their last task of a round.
    tail = cores * now - useful - task_overhead - packing - optimizer - unused
    return Replay(cores, len(rounds), tasks, now, useful, task_overhead, packing, optimizer, unused, max(tail, 0.0))


# ------------------------------------------------------------------------------------------------ the inputs
@dataclass(frozen=True)
class Inputs:
    """What the replay of a paper-size calibration rests on; `sources` says where each figure comes from."""

    simulation_core_seconds: dict[str, float]
    """Per test (σ3 in MPa, or "brazilian"): the cost law at the paper preset."""
    startup_seconds: float
    scheduler_seconds: float
    packing_build_seconds: dict[str, float]
    """Per geometry ("prism", "disc"): one packing's build on one core."""
    round_seconds: float
    point_cv: float
    """The coefficient of variation of one test's CPU between the points of a search."""
    packing_cv: float
    """The coefficient of variation of one test's CPU between packings at one point."""
    busy_slowdown: float
    """A simulation's CPU with every core of a machine busy over its CPU alone (not applied in the main table)."""
    gsa_evaluations: int
    tpe_evaluations: int
    bayesian_posterior_evaluations: int
    """Evaluations after the design, spread over at least BayesianSettings.stable_rounds rounds."""
    sources: dict[str, str]
    packing_build_exponent: float = 4 / 3
    """A packing's build ∝ N to this power: measured where test_type_costs.json has its fit, else assumed."""


TESTS: tuple[float | None, ...] = (1.0, 5.0, 10.0, 0.0, None)
"""The lab tests in submission order: triaxials at 1, 5 and 10 MPa, the UCS test, the Brazilian disc (None)."""
REPLICATES = 2
PARAMETERS = 3
GSA_EVALUATIONS = 68
"""The thesis's Table 4.1: 68 ± 47 evaluations of GSA to its R2 target."""
ROUND_SECONDS = 60.0
"""Assumed: the optimizer between rounds. TPE's is seconds (docs/benchmarks.md); the bayesian method's surrogate fit
and posterior sampling at 50–100 observations are not measured, and even 10 min a round is small against hours."""
TWO_FIDELITY_BENCHMARK = "bayesian_tiny_evals12_s0-1-10_br_predict5_scatter2_cheap0.7x24.json"
"""bench/bayesian_benchmark.py with a cheap sample: its budget on the calibration's own sample."""
PACKING_BUILD_EXPONENT = 4 / 3
"""Assumed: a packing's build grows as a test's cost does, N^(4/3) (iterations ∝ size, each ∝ N)."""


def _test_key(pressure: float | None) -> str:
    return "brazilian" if pressure is None else f"{pressure:g}"


def _pooled_cv(groups: Sequence[Sequence[float]]) -> float:
    """The root mean square of the groups' coefficients of variation (sample sd over mean)."""
    return math.sqrt(statistics.fmean((statistics.stdev(g) / statistics.fmean(g)) ** 2 for g in groups))


def measured_inputs() -> Inputs:
    """The replay's inputs from docs/data (the measurements) and the constants above (the assumptions)."""
    paper = SAMPLE_PRESETS["paper"]
    disc = paper.brazilian_disc(BrazilianProtocol())
    durations = {_test_key(p): simulation_core_seconds(paper, p) for p in TESTS}
    table32 = [t for name in ("tiny", "small")
               for t in json.loads((DATA / f"table32_{name}.json").read_text())["tests"]]
    startup = statistics.median(t["duration_s"] - t["diagnostics"]["wall_seconds"] for t in table32)
    built = [t["diagnostics"] for t in table32 if t["diagnostics"]["packing_cache_hit"] is False]
    small_spheres, small_build = built[0]["spheres"], statistics.fmean(d["packing_seconds"] for d in built)
    builds = {name: small_build * (geometry.estimated_spheres() / small_spheres) ** PACKING_BUILD_EXPONENT
              for name, geometry in (("prism", paper), ("disc", disc))}
    build_source = (f"assumed: small's measured build ({small_build:.0f} s at {small_spheres} spheres, "
                    f"table32_small.json) × N^{PACKING_BUILD_EXPONENT:.3g}")
    costs = json.loads((DATA / "test_type_costs.json").read_text())
    packing_law = costs.get("cost_law", {}).get("packing")
    if packing_law:  # measured at tiny, small and medium: the fit's extrapolation replaces the assumed growth
        builds = {name: packing_law["coefficient_s"] * geometry.estimated_spheres() ** packing_law["exponent"]
                  for name, geometry in (("prism", paper), ("disc", disc))}
        measured = [r["spheres"] for r in costs["runs"] if r.get("packing_cpu_seconds")]
        build_source = (f"extrapolated from {len(measured)} builds measured at {min(measured):,}–{max(measured):,} "
                        f"spheres (test_type_costs.json): CPU ∝ N^{packing_law['exponent']:.2f}")
    exponent = packing_law["exponent"] if packing_law else PACKING_BUILD_EXPONENT
    paper_builds = [run["packing_seconds"] for run in paper_runs() if run["packing_cache_hit"] is False]
    if paper_builds:
        measured = paper_builds[0]
        builds = {"prism": measured, "disc": measured * (disc.estimated_spheres() / paper.estimated_spheres())
                  ** PACKING_BUILD_EXPONENT}
        build_source = "prism measured (paper_run.json); disc scaled from it by N^(4/3)"
    size_runs = json.loads((DATA / "size_effect.json").read_text())["runs"]
    packing_groups: dict[tuple[str, float], list[float]] = {}
    for run in size_runs:
        if run["spheres"] >= 400:  # the 164-sphere prism's CPU is mostly its process's start
            packing_groups.setdefault((run["size"], run["confining_pressure_mpa"]), []).append(run["cpu_seconds"])
    stopping = json.loads((DATA / "early_stopping_tiny_gsa_evals120_sigma3-1_lab101.json").read_text())["rows"]
    point_groups = [[e["cpu_seconds"] for e in row["runs"]["without"]["rows"] if e["cpu_seconds"] and not e["failure"]]
                    for row in stopping]
    peers = json.loads((DATA / "peers_tiny_evals40_sigma3-1_lab101.json").read_text())["runs"]
    to_floor = {m: statistics.median(r["evaluations_to_floor"] or r["budget"] + 1 for r in peers if r["method"] == m)
                for m in ("gsa", "tpe")}
    bayes = json.loads((DATA / "bayesian_tiny_evals24_s0-1-10_br_predict5_scatter2.json").read_text())
    design = BayesianSettings(batch_size=bayes["batch_size"]).design_size(PARAMETERS)
    scheduler_seconds = json.loads(SCHEDULER_RESULTS.read_text())["per_task_seconds"]
    throughput = json.loads((DATA / "throughput_tiny.json").read_text())["rows"]
    cpu = {(r["executor"], r["workers"]): r["cpu_seconds"] / r["simulations"] for r in throughput}
    busy = statistics.fmean(cpu[executor, 2] / cpu[executor, 1] for executor in ("local", "dask"))
    sources = {
        "simulation_core_seconds": "the cost law (demcal.cost): c measured at 478, 1,615, 5,203 and 41,622 spheres",
        "startup_seconds": "measured: median of the Yade process's wall minus its script's own, table32_*.json",
        "scheduler_seconds": "measured: Dask task round trip on loopback, dask_scheduler_latency.json",
        "packing_build_seconds": build_source,
        "round_seconds": "assumed",
        "point_cv": "measured: one test's CPU across 120 GSA points, 3 problems, tiny (early_stopping_*.json)",
        "packing_cv": "measured: CPU across 3 packings, tiny and 12.5 × 25 mm, UCS and 5 MPa (size_effect.json)",
        "busy_slowdown": "measured: CPU per simulation, 2 at once over 1, local and Dask, tiny (throughput_tiny.json)",
        "gsa_evaluations": "the thesis (Table 4.1: 68 ± 47)",
        "tpe_evaluations": f"GSA's × TPE/GSA median evaluations to the floor, {to_floor['tpe']:g}/{to_floor['gsa']:g} "
                           "(peers_*.json: tiny, one packing, σ3 = 1 MPa, 3 problems)",
        "bayesian_posterior_evaluations": f"measured budget: {bayes['max_evaluations']} evaluations at q = "
                                          f"{bayes['batch_size']}, {design} of them the design (bayesian_tiny_*.json)",
    }
    return Inputs(durations, startup, scheduler_seconds, builds, ROUND_SECONDS, _pooled_cv(point_groups),
                  _pooled_cv(list(packing_groups.values())), busy, GSA_EVALUATIONS,
                  round(GSA_EVALUATIONS * to_floor["tpe"] / to_floor["gsa"]), bayes["max_evaluations"] - design,
                  sources, exponent)


# ------------------------------------------------------------------------------------------------ the schedules
SIMULATIONS_PER_POINT = len(TESTS) * REPLICATES


def method_rounds(method: str, cores: int, inputs: Inputs,
                  batch_size: int | None = None) -> tuple[list[list[int]], int]:
    """Per round, the packings of each of its points; and the points per round (q): `batch_size`, or what the worker
    chooses for `cores`."""
    if method == "gsa":
        return [[REPLICATES]] * inputs.gsa_evaluations, 1
    if method == "tpe":
        return [[REPLICATES]] * inputs.tpe_evaluations, 1
    settings = BayesianSettings(batch_size=batch_size).sized_for(cores, SIMULATIONS_PER_POINT)
    q = settings.round_size()
    posterior_rounds = max(settings.stable_rounds, math.ceil(inputs.bayesian_posterior_evaluations / q))
    return design_rounds(settings) + [[REPLICATES] * q] * posterior_rounds, q


def design_rounds(settings: BayesianSettings) -> list[list[int]]:
    """The bayesian design's rounds on the paper prism, each point's packings: its scatter points first."""
    q = settings.round_size()
    packings = [max(REPLICATES, settings.scatter_packings) if k < settings.scatter_points else REPLICATES
                for k in range(settings.design_size(PARAMETERS))]
    return [packings[k:k + q] for k in range(0, len(packings), q)]


def lognormal_factor(rng: np.random.Generator, cv: float) -> float:
    """A factor drawn from a lognormal distribution of mean 1 and coefficient of variation `cv`."""
    sigma = math.sqrt(math.log1p(cv**2))
    return float(rng.lognormal(-sigma**2 / 2, sigma))


def schedule(points: list[list[int]], inputs: Inputs, rng: np.random.Generator | None = None,
             slowdown: float = 1.0) -> list[list[Simulation]]:
    """The rounds' simulations in submission order: per point, each σ3 on its packings (replicate r on packing
    seed 1 + r), then its discs; with `rng`, durations scaled by the measured spreads; all by `slowdown`."""
    rounds = []
    for round_points in points:
        simulations = []
        for packings in round_points:
            point = lognormal_factor(rng, inputs.point_cv) if rng is not None else 1.0
            for pressure in TESTS:
                geometry = "disc" if pressure is None else "prism"
                for replicate in range(packings):
                    factor = lognormal_factor(rng, inputs.packing_cv) if rng is not None else 1.0
                    simulations.append(Simulation(
                        inputs.simulation_core_seconds[_test_key(pressure)] * point * factor * slowdown,
                        f"{geometry} {1 + replicate}"))
        rounds.append(simulations)
    return rounds


def overheads(inputs: Inputs, node_cores: int | None = None) -> Overheads:
    """The measured and assumed overheads; packings named as `schedule` names them."""
    builds = {f"{geometry} {seed}": seconds for geometry, seconds in inputs.packing_build_seconds.items()
              for seed in range(1, 1 + max(REPLICATES, BayesianSettings().scatter_packings))}
    return Overheads(inputs.startup_seconds, inputs.scheduler_seconds, builds, inputs.round_seconds, node_cores)


# ------------------------------------------------------------------------------------------------ the replays
METHODS = ("gsa", "tpe", "bayesian")
CORES = (2, 16, 64, 256)
SPREAD_SEEDS = 20
LOCAL_EVALUATIONS = 12
"""The held-out benchmarks' local exploration (`uncertainty.local_evaluations`): calibrate runs as many of its
points at once as the cluster runs (cores over a point's simulations, at least one)."""


def mean_replay(replays: Sequence[Replay]) -> Replay:
    """Every field averaged over the replays (of one schedule's shape)."""
    first = replays[0]
    means = {name: statistics.fmean(getattr(r, name) for r in replays) for name, value in asdict(first).items()
             if isinstance(value, float)}
    return replace(first, **means)


def replay_method(method: str, cores: int, inputs: Inputs, spread_seeds: int = SPREAD_SEEDS,
                  longest_first: bool = False, node_cores: int | None = None, slowdown: float = 1.0,
                  local_evaluations: int = 0, local_at_once: bool = True, batch_size: int | None = None) -> dict:
    """One method on `cores`: the replay at the cost law's durations and the mean of `spread_seeds` replays with
    the measured spreads (seeds 0, 1, ...), and what the wall time is lost to. `local_evaluations` more points
    after the search: in rounds of as many points as the cores run, as `calibrate` runs them, or with
    `local_at_once` False one a round (as it ran them before 2026-12-18)."""
    points, q = method_rounds(method, cores, inputs, batch_size)
    at_once = max(1, cores // SIMULATIONS_PER_POINT) if local_at_once else 1
    local = [[REPLICATES] * len(range(k, min(k + at_once, local_evaluations)))
             for k in range(0, local_evaluations, at_once)]
    points = points + local
    costs = overheads(inputs, node_cores)

    def run(rng: np.random.Generator | None) -> Replay:
        return replay(schedule(points, inputs, rng, slowdown), cores, costs, longest_first)

    plain = run(None)
    spread = mean_replay([run(np.random.default_rng(seed)) for seed in range(spread_seeds)]) if spread_seeds else plain
    capacity = cores * spread.wall_seconds
    losses = {"unused cores": spread.unused_core_seconds, "waiting for a round's slowest": spread.tail_core_seconds,
              "packing builds": spread.packing_core_seconds, "startup and scheduler": spread.task_overhead_core_seconds,
              "optimizer": spread.optimizer_core_seconds}
    return {"method": method, "cores": cores, "q": q, "rounds": plain.rounds, "points": sum(map(len, points)),
            "simulations": plain.tasks, "core_hours": plain.useful_core_seconds / 3600,
            "wall_hours": plain.wall_hours, "efficiency": plain.efficiency,
            "wall_hours_spread": spread.wall_hours, "efficiency_spread": spread.efficiency,
            "widest_round": max(sum(p * len(TESTS) for p in r) for r in points),
            "losses": {name: seconds / capacity for name, seconds in losses.items()}}


def limit(row: dict, inputs: Inputs) -> str:
    """The one or two largest losses, in words."""
    slowest = max(inputs.simulation_core_seconds.values()) / 3600
    words = {"unused cores": f"rounds of ≤ {row['widest_round']} simulations on {row['cores']} cores",
             "waiting for a round's slowest": f"each round waits for its slowest test ({slowest:.1f} h at 10 MPa) "
                                              "and stragglers",
             "packing builds": "the first round waits for the packing builds",
             "startup and scheduler": "process startup and the scheduler",
             "optimizer": "the optimizer between rounds"}
    ranked = sorted(row["losses"].items(), key=lambda item: -item[1])
    said = [f"{words[name]} ({share:.0%} of core-time)" for name, share in ranked[:2] if share >= 0.05]
    return "; ".join(said) or "the work itself: every core busy"


def cheap_inputs(inputs: Inputs, scale: float) -> Inputs:
    """The inputs of the paper prism scaled by `scale` in every dimension (the cheap sample of two fidelities):
    its tests' durations by the cost law, its packings' builds by their growth with the spheres."""
    paper = SAMPLE_PRESETS["paper"]
    cheap = paper.scaled(scale)
    growth = (cheap.estimated_spheres() / paper.estimated_spheres()) ** inputs.packing_build_exponent
    return replace(inputs, simulation_core_seconds={_test_key(p): simulation_core_seconds(cheap, p) for p in TESTS},
                   packing_build_seconds={k: v * growth for k, v in inputs.packing_build_seconds.items()})


def replay_two_fidelities(cores: int, inputs: Inputs, scale: float, cheap_points: int, posterior_rounds: int,
                          spread_seeds: int = SPREAD_SEEDS) -> float:
    """The bayesian method with a cheap sample: its design of `cheap_points` on the paper prism scaled by `scale`,
    then the design on the paper prism (D + 1 points, its scatter points first) and `posterior_rounds` rounds of
    q; the two phases run one after the other. Its mean wall time in hours with the measured spreads."""
    settings = BayesianSettings(low_fidelity_scale=scale, low_fidelity_points=cheap_points) \
        .sized_for(cores, SIMULATIONS_PER_POINT)
    q = settings.round_size()
    cheap_rounds = [[REPLICATES] * q] * (settings.low_fidelity_design_size() // q)
    target_rounds = design_rounds(settings) + [[REPLICATES] * q] * posterior_rounds
    walls = []
    for seed in range(spread_seeds):
        rng = np.random.default_rng(seed)
        walls.append(sum(replay(schedule(rounds, phase_inputs, rng), cores, overheads(phase_inputs)).wall_hours
                         for rounds, phase_inputs in ((cheap_rounds, cheap_inputs(inputs, scale)),
                                                      (target_rounds, inputs))))
    return statistics.fmean(walls)


def sensitivity(inputs: Inputs, cores: int) -> list[dict]:
    """Each method's mean wall time with the spreads at `cores`, one input changed at a time."""
    paper, small = SAMPLE_PRESETS["paper"], SAMPLE_PRESETS["small"]
    linear = {name: seconds / (paper.estimated_spheres() / small.estimated_spheres())
              ** (inputs.packing_build_exponent - 1)
              for name, seconds in inputs.packing_build_seconds.items()}
    variants: list[tuple[str, Inputs, dict]] = [
        ("as in the table (measured spreads)", inputs, {}),
        ("no spread (the cost law's durations)", inputs, {"spread_seeds": 0}),
    ]
    if inputs.sources["packing_build_seconds"].startswith("assumed"):
        variants.append((f"packing builds ∝ N instead of N^{inputs.packing_build_exponent:.2f}",
                         replace(inputs, packing_build_seconds=linear), {}))
    variants += [
        ("packings built before the calibration", replace(inputs, packing_build_seconds={}), {}),
        ("a packing cache per 16-core node, not one shared", inputs, {"node_cores": 16}),
        ("longest simulation first in a round", inputs, {"longest_first": True}),
        (f"every simulation {inputs.busy_slowdown - 1:.0%} slower (a machine's cores all busy)", inputs,
         {"slowdown": inputs.busy_slowdown}),
        (f"+{LOCAL_EVALUATIONS} local evaluations, one at a time (as calibrate ran them before 2026-12-18)", inputs,
         {"local_evaluations": LOCAL_EVALUATIONS, "local_at_once": False}),
        (f"+{LOCAL_EVALUATIONS} local evaluations, as many at once as the cores run (as calibrate runs them)", inputs,
         {"local_evaluations": LOCAL_EVALUATIONS}),
        ("scheduler latency 1 s a task", replace(inputs, scheduler_seconds=1.0), {}),
        ("optimizer 10 min a round", replace(inputs, round_seconds=600.0), {}),
    ]
    rows = []
    for name, changed, options in variants:
        rows.append({"variant": name, **{m: replay_method(m, cores, changed, **options)["wall_hours_spread"]
                                         for m in METHODS}})
    for gsa in (GSA_EVALUATIONS - 47, GSA_EVALUATIONS + 47):  # the thesis's 68 ± 47
        tpe = round(gsa * inputs.tpe_evaluations / inputs.gsa_evaluations)
        rows.append({"variant": f"GSA at {gsa} evaluations (TPE {tpe})", "bayesian": None,
                     **{m: replay_method(m, cores, replace(inputs, gsa_evaluations=gsa, tpe_evaluations=tpe))
                        ["wall_hours_spread"] for m in ("gsa", "tpe")}})
    q = 2 * (cores // SIMULATIONS_PER_POINT)
    rows.append({"variant": f"bayesian: q = {q} (twice the worker's rule), longest first", "gsa": None, "tpe": None,
                 "bayesian": replay_method("bayesian", cores, inputs, longest_first=True, batch_size=q)
                 ["wall_hours_spread"]})
    posterior = 2 * inputs.bayesian_posterior_evaluations
    rows.append({"variant": f"bayesian: {posterior} evaluations after the design", "gsa": None, "tpe": None,
                 "bayesian": replay_method("bayesian", cores, replace(inputs, bayesian_posterior_evaluations=posterior))
                 ["wall_hours_spread"]})
    two = DATA / TWO_FIDELITY_BENCHMARK
    if two.exists():  # the budget the two-fidelity benchmark measured at tiny, after its design
        measured = json.loads(two.read_text())
        q = measured["batch_size"]
        after = (measured["max_evaluations"] - BayesianSettings(batch_size=q, low_fidelity_scale=0.5)
                 .design_size(PARAMETERS)) // q
        stop = BayesianSettings().stable_rounds
        for rounds, why in ((after, "as benchmarked"), (stop, "as the posterior stop needs")):
            rows.append({"variant": f"bayesian, two fidelities: 24 points at medium (scale 0.5), then the paper "
                                    f"prism's design and {rounds} round{'s' * (rounds > 1)} ({why})",
                         "gsa": None, "tpe": None, "bayesian": replay_two_fidelities(cores, inputs, 0.5, 24, rounds)})
    return rows


# ------------------------------------------------------------------------------------------------ Dask's latency
def measure_scheduler(tasks: int = 200, burst: int = 256) -> dict:
    """A loopback LocalCluster of one single-threaded worker process: the median round trip of one no-op task
    (submit to result, one at a time), and the time per task of a burst submitted at once."""
    import distributed
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        client.submit(abs, -1, pure=False).result()  # the worker's first task imports what it needs
        trips = []
        for k in range(tasks):
            started = time.perf_counter()
            client.submit(abs, -k, pure=False).result()
            trips.append(time.perf_counter() - started)
        started = time.perf_counter()
        client.gather([client.submit(abs, -k, pure=False) for k in range(burst)])
        burst_seconds = time.perf_counter() - started
    return {"tasks": tasks, "round_trip_median_seconds": statistics.median(trips),
            "round_trip_p95_seconds": float(np.percentile(trips, 95)), "burst": burst,
            "burst_seconds_per_task": burst_seconds / burst,
            "per_task_seconds": max(statistics.median(trips), burst_seconds / burst),
            "distributed": distributed.__version__, "machine": "2 cores (one busy with a Yade run), loopback"}


# ------------------------------------------------------------------------------------------------ the CLI
def _hours(value: float) -> str:
    """Whole hours beyond 100, tenths below: 24.1 h is not 24 h."""
    return f"{value:,.0f}" if value >= 100 else f"{value:.1f}"


def table(rows: list[dict], inputs: Inputs) -> str:
    lines = ["| method | cores | q | rounds | simulations | core-hours | wall (h), cost law | wall (h), with spread "
             "| efficiency | what limits it |", "|---|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        lines.append(f"| {row['method']} | {row['cores']} | {row['q']} | {row['rounds']} | {row['simulations']} | "
                     f"{row['core_hours']:,.0f} | {_hours(row['wall_hours'])} | {_hours(row['wall_hours_spread'])} | "
                     f"{row['efficiency_spread']:.0%} | {limit(row, inputs)} |")
    return "\n".join(lines)


def _or_dash(value: float | None) -> str:
    return "–" if value is None else _hours(value)


def sensitivity_table(rows: list[dict], cores: int) -> str:
    lines = [f"| at {cores} cores: wall (h), with spread | GSA | TPE | bayesian |", "|---|---|---|---|"]
    lines += [f"| {r['variant']} | " + " | ".join(_or_dash(r[m]) for m in METHODS) + " |" for r in rows]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--measure-scheduler", action="store_true", help=f"measure Dask's latency into "
                        f"{SCHEDULER_RESULTS.relative_to(ROOT)} and stop")
    parser.add_argument("--cores", type=int, nargs="+", default=list(CORES))
    parser.add_argument("--sensitivity-cores", type=int, default=64)
    parser.add_argument("--spread-seeds", type=int, default=SPREAD_SEEDS)
    args = parser.parse_args()
    if args.measure_scheduler:
        measured = measure_scheduler()
        SCHEDULER_RESULTS.write_text(json.dumps(measured, indent=1))
        print(json.dumps(measured, indent=1))
        return
    inputs = measured_inputs()
    rows = [replay_method(m, n, inputs, args.spread_seeds) for m in METHODS for n in args.cores]
    for row in rows:
        row["limit"] = limit(row, inputs)
    sensitivities = sensitivity(inputs, args.sensitivity_cores)
    RESULTS.write_text(json.dumps({"inputs": asdict(inputs), "spread_seeds": args.spread_seeds, "rows": rows,
                                   "sensitivity_cores": args.sensitivity_cores, "sensitivity": sensitivities},
                                  indent=1, allow_nan=False))
    print(table(rows, inputs))
    print()
    print(sensitivity_table(sensitivities, args.sensitivity_cores))


if __name__ == "__main__":
    main()
