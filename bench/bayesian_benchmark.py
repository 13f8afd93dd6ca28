"""Credible intervals on held-out problems: the bayesian method against GSA and TPE, one budget each.

    .venv/bin/python bench/bayesian_benchmark.py                   # 3 truths × 3 lab packings × 3 methods, tiny
    .venv/bin/python bench/bayesian_benchmark.py --report          # the table from what is stored
    .venv/bin/python bench/bayesian_benchmark.py --truths soft --lab-seeds 201 --methods bayesian   # one problem
    .venv/bin/python bench/bayesian_benchmark.py --methods bayesian --lab-seeds 201 --pressures 1 10 \
        --no-brazilian --max-evaluations 30 --batch-size 4 --predict-pressure 5     # the session's cheaper run
    .venv/bin/python bench/bayesian_benchmark.py ... --lab-data values   # peak strengths and E, ν, no curves

The problems are new: truths and lab packings that no default was tuned on (the early-stopping, peers and
held-out benchmarks used bench/heldout.py's truths on lab packings 101–103). Each problem's lab tests are made
by Yade at the truth, each test on its own packing as a lab's specimens are (lab seed 201, 202 or 203, plus 10
for each test after the first): triaxials at σ3 = 1 and 10 MPa, a UCS test and a Brazilian disc's strength; the
model runs on packing 1 (and the bayesian design's scatter points on 1, 2 and 3). (φb, t, Em) are free within
the thesis's bounds.

For every run, every method's evaluations feed the same surrogate posterior (the default interval method), so
the columns compare where each search put its simulations:
- evaluations and (bayesian) rounds to the honest floor, the truth's own R2 on the model's packing;
- the best point's relative errors;
- per parameter, whether the 50 % and 90 % credible intervals cover the truth, and their widths as shares of
  the bounds (coverage and width are reported together: an interval that covers by spanning the bounds fails
  the width column).

Every simulation is cached by content (bench/simulation_cache.py), every method is deterministic for its seed,
and each finished run is kept in var/bench-bayesian/: an interrupted benchmark resumes where it stopped.
With `--predict-pressure P`, a lab test the fit did not see (a triaxial at σ3 = P, made at the truth on the lab
packing) is predicted: the model simulates it at 8 of the posterior's equally weighted draws, and the report
gives the lab's peak σd and E50 beside the draws' mean and spread, and whether the lab value lies within the
draws' range widened by the packings' own scatter (the sd across the model's replicate runs is not measured
here: the range of 8 draws is the band).

Results: docs/data/bayesian_<preset>_evals<N>[_<tests>].json. Cost at tiny: about 4 simulations of ~25 s per
evaluation with the default tests.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Sequence

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.heldout import FREE_BOUNDS, THESIS_START  # noqa: E402
from bench.simulation_cache import CachedSimulations  # noqa: E402
from demcal.bayes import BayesianSettings  # noqa: E402
from demcal.calibration import CalibrationProblem, EvaluationRecord, calibrate, evaluate_microparameters  # noqa: E402
from demcal.curves import LabTest  # noqa: E402
from demcal.executor import simulations_of  # noqa: E402
from demcal.labtests import BrazilianTest, ModulusTest, SimulatedTest, StrengthTest, ValueTest  # noqa: E402
from demcal.labtests.moduli import modulus_over, poisson_over  # noqa: E402
from demcal.macro import properties_of_test  # noqa: E402
from demcal.observations import observation, outcome_curves, posterior_uncertainty  # noqa: E402
from demcal.optimizer import OptimizerSettings, on_cheap_sample  # noqa: E402
from demcal.parameters import complete_microparameters  # noqa: E402
from demcal.posterior import evenly_spaced_draws  # noqa: E402
from demcal.presets import SAMPLE_PRESETS  # noqa: E402
from demcal.scatter_prior import scatter_prior_for  # noqa: E402
from demcal.surrogate import FeatureSpace, Observation  # noqa: E402
from demcal.uncertainty import EvaluatedPoint  # noqa: E402

TRUTHS = {
    "soft": {"phi_b_deg": 15.0, "t_mpa": 7.0, "em_gpa": 30.0},
    "dense": {"phi_b_deg": 30.0, "t_mpa": 12.0, "em_gpa": 95.0},
    "brittle": {"phi_b_deg": 35.0, "t_mpa": 2.5, "em_gpa": 60.0},
    # Out of sample for the scatter points' own packings (2026-12-18), which were chosen on the three above: run on
    # lab packings 204 and 205 only.
    "tough": {"phi_b_deg": 20.0, "t_mpa": 13.0, "em_gpa": 70.0},
    "granular": {"phi_b_deg": 45.0, "t_mpa": 5.0, "em_gpa": 45.0},
    "glassy": {"phi_b_deg": 27.0, "t_mpa": 4.0, "em_gpa": 110.0},
    # Out of sample for the second specimen at the highest σ3 (2026-12-18), which was chosen on the three above: run
    # with --problems, each truth on lab packings of its own (301–309), so that every problem is its own draw.
    "hard": {"phi_b_deg": 42.0, "t_mpa": 11.0, "em_gpa": 100.0},
    "weak": {"phi_b_deg": 13.0, "t_mpa": 2.0, "em_gpa": 18.0},
    "middling": {"phi_b_deg": 33.0, "t_mpa": 6.5, "em_gpa": 55.0},
    # Out of sample for the preset's measured packing scatter (demcal.scatter_prior, 2026-12-18), which was chosen
    # on the 9 draws above: run with --problems on lab packings 401–406.
    "stiff": {"phi_b_deg": 38.0, "t_mpa": 8.0, "em_gpa": 80.0},
    "crumbly": {"phi_b_deg": 20.0, "t_mpa": 3.5, "em_gpa": 25.0},
    "cohesive": {"phi_b_deg": 27.0, "t_mpa": 9.5, "em_gpa": 40.0},
}
LAB_PACKING_SEEDS = (201, 202, 203)
MODEL_PACKING_SEED = 1
PRESSURES_MPA = (0.0, 1.0, 10.0)
METHODS = ("bayesian", "gsa", "tpe", "grainlearning")
LEVELS = ("50", "90")


SPECIMEN_SEED_STEP = 10
"""The lab's k-th test is made on packing lab_seed + 10·k: every lab test is its own specimen, as in a lab."""


def lab_problem(cache: CachedSimulations, truth: str, lab_seed: int, pressures: Sequence[float] = PRESSURES_MPA,
                brazilian: bool = True, lab_data: str = "curves", scatter_prior: bool = False) -> CalibrationProblem:
    """The lab's tests at the truth, each on its own packing; with `lab_data` "values", what a lab that reports
    no curves gives of the same specimens: each one's peak strength and its E and ν at 40–60 % of its peak. With
    `scatter_prior`, the preset's measured packing scatter is the noise's prior, as the worker sets it."""
    values = complete_microparameters(TRUTHS[truth])
    discs_asked = [(values, None, lab_seed + SPECIMEN_SEED_STEP * len(pressures))] if brazilian else []
    runs = cache.run_many([(values, p, lab_seed + SPECIMEN_SEED_STEP * k) for k, p in enumerate(pressures)]
                          + discs_asked)
    lab_tests = [LabTest(p, run.curves) for p, run in zip(pressures, runs, strict=False)]
    discs = [BrazilianTest(runs[-1].curves.tensile_strength_mpa)] if brazilian else []
    value_tests: list[ValueTest] = []
    if lab_data == "values":
        for test in lab_tests:
            curves, pressure = test.curves, test.confining_pressure_mpa
            value_tests += [StrengthTest(pressure, pressure + float(max(curves.deviatoric_stress_mpa))),
                            ModulusTest(pressure, modulus_over(curves, None), poisson_over(curves, None))]
        lab_tests = []
    return CalibrationProblem(lab_tests, dict(FREE_BOUNDS), dict(THESIS_START), max_consecutive_failures=1000,
                              simulated_tests=discs, value_tests=value_tests,
                              scatter_prior=scatter_prior_for(cache.sample) if scatter_prior else None)


MACRO_KEYS = ("peak_deviatoric_stress_mpa", "youngs_modulus_gpa")


def specimen_scatter(records: Sequence[EvaluationRecord]) -> dict[str, float | None]:
    """Per macro property: one specimen's relative sd between packings, pooled (as a mean variance) over the
    evaluations that ran on several packings and over their compression tests; None where none did."""
    shares: dict[str, list[float]] = {key: [] for key in MACRO_KEYS}
    for record in records:
        if record.replicates < 2 or record.failure:
            continue
        for pressure, runs in outcome_curves(record.outcomes)[0].items():
            macros = [properties_of_test(pressure, curves) for curves in runs]
            for key in MACRO_KEYS:
                values = [getattr(m, key) for m in macros if getattr(m, key) is not None]
                if len(values) > 1 and statistics.mean(values) != 0:
                    shares[key].append((statistics.stdev(values) / statistics.mean(values)) ** 2)
    return {key: statistics.mean(v) ** 0.5 if v else None for key, v in shares.items()}


def predict_unseen(cache: CachedSimulations, truth: str, lab_seed: int, pressure: float, posterior: dict,
                   scatter: dict[str, float | None], draws: int = 8) -> dict:
    """The posterior's prediction of a triaxial at σ3 = `pressure` that the fit did not see, by simulation at
    `draws` of its samples (chosen as `POST /calibrations/{id}/predictions` chooses them). Its 95 % band: the draws'
    mean ± 1.96 times the root of their variance plus a lab specimen's noise about the model on one packing,
    2·(relative scatter × mean)² (`scatter`, from the calibration's own scatter points)."""
    lab = cache.run(complete_microparameters(TRUTHS[truth]), pressure, lab_seed + SPECIMEN_SEED_STEP * 9)
    chosen = evenly_spaced_draws(posterior, draws)
    outcomes = cache.run_many([(complete_microparameters(point), pressure, MODEL_PACKING_SEED) for point in chosen])
    lab_macro = properties_of_test(pressure, lab.curves)
    predicted = [properties_of_test(pressure, o.curves) for o in outcomes if o.failure is None]
    report = {"confining_pressure_mpa": pressure, "draws": len(chosen), "failed": len(chosen) - len(predicted)}
    for key in MACRO_KEYS:
        values = [getattr(m, key) for m in predicted if getattr(m, key) is not None]
        lab_value = getattr(lab_macro, key)
        mean = statistics.mean(values) if values else None
        sd = statistics.stdev(values) if len(values) > 1 else None
        band = None
        if mean is not None and sd is not None and scatter.get(key) is not None:
            half = 1.96 * (sd**2 + 2 * (scatter[key] * mean) ** 2) ** 0.5  # type: ignore[operator]
            band = [mean - half, mean + half]
        report[key] = {"lab": lab_value, "mean": mean, "sd": sd,
                       "range": [min(values), max(values)] if values else None,
                       "within_range": bool(values) and min(values) <= lab_value <= max(values),
                       "specimen_scatter": scatter.get(key), "band": band,
                       "within_band": None if band is None else band[0] <= lab_value <= band[1]}
    return report


GRAINLEARNING_SAMPLES = 8
"""GrainLearning's samples per iteration: its first iteration a Halton design, the next ones drawn from its filter's
posterior; each iteration's samples run at once, as the bayesian method's q points do."""


def grainlearning_search(problem: CalibrationProblem, simulator, seed: int, budget: int) -> list[EvaluationRecord]:
    """GrainLearning 2.0.5's iterative Bayesian filter (bench/peers.py: its settings, and its observations of the
    problem's curves and disc). Install it with `.venv/bin/pip install --no-deps grainlearning==2.0.5`."""
    from bench.peers import BudgetSpent, grainlearning_calibration, lab_grid, observables
    from demcal.calibration import evaluate
    from demcal.optimizer import Proposal

    records: list[EvaluationRecord] = []
    grid, scales, lab = lab_grid(problem)

    def callback(calibration) -> None:
        points = [tuple(float(v) for v in x) for x in calibration.system.param_data][:budget - len(records)]
        first = len(records)
        with ThreadPoolExecutor(max_workers=len(points)) as pool:
            records.extend(pool.map(lambda k: evaluate(problem, simulator, Proposal(first + k, points[k])),
                                    range(len(points))))
        if len(records) >= budget:
            raise BudgetSpent
        calibration.system.set_sim_data([observables(problem, r, grid, scales) for r in records[first:]])

    calibration = grainlearning_calibration(problem, lab, grid[0], GRAINLEARNING_SAMPLES, budget, seed, callback)
    try:
        calibration.run()
    except BudgetSpent:
        pass
    return records


def search(cache: CachedSimulations, method: str, truth: str, lab_seed: int, args):
    """(the problem, its evaluations in index order, the optimizer's result; None for GrainLearning)."""
    problem = lab_problem(cache, truth, lab_seed, args.pressures, args.brazilian, args.lab_data,
                          getattr(args, "scatter_prior", "none") == "measured")
    if method == "grainlearning":
        return problem, grainlearning_search(problem, cache.simulator(MODEL_PACKING_SEED), lab_seed,
                                             args.max_evaluations), None
    scale = getattr(args, "low_fidelity_scale", None)  # bench/posterior_variants.py runs one fidelity
    own = BayesianSettings(batch_size=args.batch_size, scatter_points=args.scatter_points, low_fidelity_scale=scale,
                           low_fidelity_points=getattr(args, "low_fidelity_points", 24)) \
        if method == "bayesian" else None
    # With two fidelities the budget is the calibration's own sample's: the cheap design comes on top.
    cheap = own.low_fidelity_design_size() if own is not None else 0
    settings = OptimizerSettings(method=method, seed=lab_seed, max_evaluations=args.max_evaluations + cheap,
                                 target_r2=0.0, early_stopping=False, method_settings=own)
    records: list[EvaluationRecord] = []
    cheap_simulator = CachedSimulations(cache.directory, cache.sample.scaled(scale), parallel=cache.parallel) \
        .simulator(MODEL_PACKING_SEED) if scale else None
    result = calibrate(problem, cache.simulator(MODEL_PACKING_SEED), settings, records.append,
                       low_fidelity_simulator=cheap_simulator)
    records.sort(key=lambda r: r.index)
    return problem, records, result


def records_posterior(problem: CalibrationProblem, records: Sequence[EvaluationRecord], seed: int,
                      simulated_tests: Sequence[SimulatedTest] | None = None):
    """The surrogate posterior of a search's evaluations, on the problem's tests with a simulation of their own or
    on `simulated_tests` (bench/posterior_variants.py leaves the disc out)."""
    tests = problem.simulated_tests if simulated_tests is None else list(simulated_tests)
    seen = records_observations(problem, records, tests)[1]
    return posterior_uncertainty(problem.lab_tests, tests, problem.bounds, seen[False],
                                 [EvaluatedPoint(r.index, r.parameters, r.r2) for r in records if not is_cheap(r)], 1,
                                 seed=seed, value_tests=problem.value_tests, low_fidelity_observations=seen[True],
                                 scatter_prior=problem.scatter_prior)


def records_observations(problem: CalibrationProblem, records: Sequence[EvaluationRecord],
                         simulated_tests: Sequence[SimulatedTest]
                         ) -> tuple[FeatureSpace, dict[bool, list[Observation]]]:
    """(the problem's feature space with `simulated_tests`, what the surrogate learns of each evaluation: on the
    calibration's sample under False, on a cheap one under True)."""
    space, kept = FeatureSpace.of(problem.lab_tests, simulated_tests, problem.value_tests, problem.scatter_prior), \
        simulations_of(simulated_tests)
    seen: dict[bool, list[Observation]] = {False: [], True: []}
    for r in records:
        curves, specimens = outcome_curves(r.outcomes)
        seen_here = observation(space, tuple(r.parameters.values()), r.r2 is None, curves,
                                {name: runs for name, runs in specimens.items() if name in kept})
        if seen_here is not None:
            seen[is_cheap(r)].append(seen_here)
    return space, seen


def is_cheap(record: EvaluationRecord) -> bool:
    """On the cheap sample of two fidelities."""
    return on_cheap_sample(record.optimizer_fields)


def run_one(cache: CachedSimulations, method: str, truth: str, lab_seed: int, args) -> dict:
    kept = ROOT / "var" / "bench-bayesian" / \
        f"{args.preset}_{method}_{truth}_lab{lab_seed}_{args.max_evaluations}{tests_label(args)}" \
        f"{f'_scatter{args.scatter_points}{fidelity_label(args)}' if method == 'bayesian' else ''}" \
        f"{prior_label(args)}.json"
    if kept.exists():
        report = json.loads(kept.read_text())
        if "unseen_test" in report and "band" not in report["unseen_test"]["peak_deviatoric_stress_mpa"]:
            # Kept before the band was reported: its simulations are cached, the band costs none.
            records = search(cache, method, truth, lab_seed, args)[1]  # every simulation cached
            report["unseen_test"] = predict_unseen(cache, truth, lab_seed, args.predict_pressure,
                                                   report["uncertainty"]["posterior"], specimen_scatter(records))
            kept.write_text(json.dumps(report))
        return report
    problem, all_records, result = search(cache, method, truth, lab_seed, args)
    records = [r for r in all_records if not is_cheap(r)]  # the calibration's own sample's
    floor = evaluate_microparameters(problem.lab_tests, cache.simulator(MODEL_PACKING_SEED),
                                     complete_microparameters(TRUTHS[truth]), {}, 0,
                                     simulated_tests=problem.simulated_tests, value_tests=problem.value_tests).r2
    uncertainty = records_posterior(problem, all_records, lab_seed)
    truth_values = TRUTHS[truth]
    reached = next((k + 1 for k, r in enumerate(records)
                    if r.r2 is not None and r.r2 <= floor), None)
    best = min((r for r in records if r.r2 is not None), key=lambda r: r.r2, default=None)
    posterior = uncertainty.posterior or {"intervals": {}}
    report = {
        "method": method, "truth": truth, "lab_seed": lab_seed, "floor": floor,
        "stop_reason": result.stop_reason if result else "budget",
        "evaluations": len(records), "evaluations_to_floor": reached,
        # The calibration's own sample's rounds: the cheap design's (whole rounds of q) before them not counted.
        "rounds_to_floor": int(records[reached - 1].optimizer_fields.get("round", -1)) + 1
        - (len(all_records) - len(records)) // args.batch_size if reached and method == "bayesian" else None,
        "best_r2": best.r2 if best else None,
        "relative_errors": {n: abs(best.parameters[n] - v) / v for n, v in truth_values.items()} if best else None,
        "coverage": {n: {level: levels[level]["lower"] <= truth_values[n] <= levels[level]["upper"]
                         for level in LEVELS} for n, levels in posterior["intervals"].items()},
        "width": {n: {level: levels[level]["share_of_bounds"] for level in LEVELS}
                  for n, levels in posterior["intervals"].items()},
        "bands_covering_lab": [band["covers_lab"] for band in posterior.get("bands", [])],
        "uncertainty": uncertainty.to_dict(),
        "cpu_seconds": sum(r.cpu_seconds or 0.0 for r in records),
        "low_fidelity_evaluations": len(all_records) - len(records),
        "low_fidelity_cpu_seconds": sum(r.cpu_seconds or 0.0 for r in all_records if is_cheap(r)),
    }
    if args.predict_pressure is not None and posterior.get("samples"):
        report["unseen_test"] = predict_unseen(cache, truth, lab_seed, args.predict_pressure, posterior,
                                               specimen_scatter(records))
    kept.parent.mkdir(parents=True, exist_ok=True)
    kept.write_text(json.dumps(report))
    print(f"{method} {truth} lab {lab_seed}: best {report['best_r2']} (floor {floor:.4f}) at {reached}", flush=True)
    return report


def fidelity_label(args) -> str:
    """'' with one fidelity, else the cheap sample's scale and its design's points."""
    return f"_cheap{args.low_fidelity_scale:g}x{args.low_fidelity_points}" if args.low_fidelity_scale else ""


def prior_label(args) -> str:
    """'_prior' where the preset's measured packing scatter is the noise's prior, '' where it is not (the runs kept
    before it was: replayed with --scatter-prior none)."""
    return "_prior" if getattr(args, "scatter_prior", "none") == "measured" else ""


def tests_label(args) -> str:
    """'' for the default tests, else the σ3 list and whether a Brazilian disc is fitted."""
    values = "_values" if args.lab_data == "values" else ""
    if tuple(args.pressures) == PRESSURES_MPA and args.brazilian and args.predict_pressure is None:
        return values
    return "_s" + "-".join(f"{p:g}" for p in args.pressures) + ("_br" if args.brazilian else "") + \
        (f"_predict{args.predict_pressure:g}" if args.predict_pressure is not None else "") + values


def unseen_markdown(runs: list[dict]) -> str:
    rows = [r for r in runs if r.get("unseen_test")]
    if not rows:
        return ""
    lines = ["", "| method | truth | lab seed | unseen σ3 | lab peak σd | predicted (mean ± sd, range) | "
             "lab E50 | predicted E50 |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        u = r["unseen_test"]

        def cell(key: str, entry: dict = u) -> str:
            e = entry[key]
            if e["mean"] is None:
                return "–"
            sd = f" ± {e['sd']:.3g}" if e["sd"] is not None else ""
            inside = "inside" if e["within_range"] else "outside"
            band = ""
            if e.get("band"):
                band = f"; 95 % band with the specimen scatter ({100 * e['specimen_scatter']:.1f} %): " \
                       f"{e['band'][0]:.3g}–{e['band'][1]:.3g}, lab {'inside' if e['within_band'] else 'outside'}"
            return f"{e['mean']:.3g}{sd} (draws {e['range'][0]:.3g}–{e['range'][1]:.3g}, lab {inside}{band})"

        lines.append(f"| {r['method']} | {r['truth']} | {r['lab_seed']} | {u['confining_pressure_mpa']:g} | "
                     f"{u['peak_deviatoric_stress_mpa']['lab']:.3g} | {cell('peak_deviatoric_stress_mpa')} | "
                     f"{u['youngs_modulus_gpa']['lab']:.3g} | {cell('youngs_modulus_gpa')} |")
    return "\n".join(lines)


def markdown(runs: list[dict]) -> str:
    lines = ["| method | problems | median evaluations to the floor | median rounds | median errors φb, t, Em | "
             "90 % coverage φb, t, Em | 50 % coverage φb, t, Em | median 90 % width φb, t, Em |",
             "|---|---|---|---|---|---|---|---|"]
    for method in METHODS:
        mine = [r for r in runs if r["method"] == method and r["coverage"]]
        if not mine:
            continue
        names = list(FREE_BOUNDS)

        def share(level: str, name: str, rows: list[dict] = mine) -> str:
            return f"{sum(r['coverage'][name][level] for r in rows)}/{len(rows)}"

        to_floor = statistics.median(r["evaluations_to_floor"] or r["evaluations"] + 1 for r in mine)
        rounds = [r["rounds_to_floor"] for r in mine if r["rounds_to_floor"]]
        lines.append(
            f"| {method} | {len(mine)} | {to_floor:g} | {statistics.median(rounds) if rounds else '–'} | "
            + ", ".join(f"{100 * statistics.median(r['relative_errors'][n] for r in mine):.0f} %" for n in names)
            + " | " + ", ".join(share("90", n) for n in names) + " | " + ", ".join(share("50", n) for n in names)
            + " | " + ", ".join(f"{100 * statistics.median(r['width'][n]['90'] for r in mine):.0f} %" for n in names)
            + " |")
    return "\n".join(lines)


def add_problem_arguments(parser: argparse.ArgumentParser) -> None:
    """The options that name kept problems of this benchmark, for the scripts that read them back
    (bench/truth_residuals.py, bench/noise_floor.py): their searches replay from the cache only when these match."""
    parser.add_argument("--problems", nargs="+", type=problem_pair, required=True, metavar="TRUTH:LAB_SEED")
    parser.add_argument("--preset", choices=sorted(SAMPLE_PRESETS), default="tiny")
    parser.add_argument("--max-evaluations", type=int, default=24)
    parser.add_argument("--batch-size", type=int, default=6)
    parser.add_argument("--pressures", nargs="+", type=float, default=[0.0, 1.0, 10.0])
    parser.add_argument("--no-brazilian", dest="brazilian", action="store_false")
    parser.add_argument("--predict-pressure", type=float, default=5.0)
    parser.add_argument("--scatter-points", type=int, default=BayesianSettings().scatter_points)
    parser.add_argument("--scatter-prior", choices=("measured", "none"), default="measured")
    parser.add_argument("--posterior-prior", action="store_true",
                        help="the preset's measured packing scatter (demcal.scatter_prior) as the noise's prior of "
                             "the posterior alone, the searches replayed as they ran (with --scatter-prior none)")
    parser.set_defaults(lab_data="curves")


def kept_searches(cache: CachedSimulations, args) -> list[tuple[str, int, tuple]]:
    """(truth, lab seed, `search`'s answer) of each of `args.problems`, replayed from the cache; with
    `--posterior-prior`, each problem then carries the preset's measured scatter (after its search, which replayed
    as it ran)."""
    searched = [(truth, seed, search(cache, "bayesian", truth, seed, args)) for truth, seed in args.problems]
    if not args.posterior_prior:
        return searched
    prior = scatter_prior_for(cache.sample)
    return [(truth, seed, (replace(problem, scatter_prior=prior), records, result))
            for truth, seed, (problem, records, result) in searched]


def problem_pair(text: str) -> tuple[str, int]:
    """'hard:301' → ('hard', 301): one truth on one lab seed's specimens."""
    truth, _, seed = text.partition(":")
    if truth not in TRUTHS or not seed.isdigit():
        raise argparse.ArgumentTypeError(f"{text!r}: want TRUTH:LAB_SEED with TRUTH one of {', '.join(TRUTHS)}")
    return truth, int(seed)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(SAMPLE_PRESETS), default="tiny")
    parser.add_argument("--max-evaluations", type=int, default=48, help="every method's budget of evaluations")
    parser.add_argument("--batch-size", type=int, default=6, help="the bayesian method's q")
    parser.add_argument("--truths", nargs="+", choices=sorted(TRUTHS), default=list(TRUTHS)[:3])
    parser.add_argument("--lab-seeds", nargs="+", type=int, default=list(LAB_PACKING_SEEDS))
    parser.add_argument("--problems", nargs="+", type=problem_pair, default=None, metavar="TRUTH:LAB_SEED",
                        help="these pairs instead of every truth on every lab seed: each problem its own lab draw")
    parser.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS))
    parser.add_argument("--parallel", type=int, default=2, help="simulations at once")
    parser.add_argument("--pressures", nargs="+", type=float, default=list(PRESSURES_MPA),
                        help="the lab's compression tests, by σ3 (MPa; 0 is a UCS test)")
    parser.add_argument("--no-brazilian", dest="brazilian", action="store_false", help="fit no Brazilian disc")
    parser.add_argument("--predict-pressure", type=float, default=None,
                        help="predict a triaxial at this σ3 that the fit did not see")
    parser.add_argument("--scatter-points", type=int, default=BayesianSettings().scatter_points,
                        help="the bayesian design's points simulated on several packings (0: none)")
    parser.add_argument("--scatter-prior", choices=("measured", "none"), default="measured",
                        help="measured: the preset's packing scatter (demcal.scatter_prior) is the noise's prior, "
                             "as in the worker; none: the evaluations' own measure alone (the runs before it)")
    parser.add_argument("--lab-data", choices=("curves", "values"), default="curves",
                        help="values: each lab specimen's peak strength and E, ν instead of its curves")
    parser.add_argument("--low-fidelity-scale", type=float, default=None,
                        help="two fidelities: the bayesian method's cheap sample, the preset scaled by this")
    parser.add_argument("--low-fidelity-points", type=int, default=BayesianSettings().low_fidelity_points,
                        help="the cheap sample's design (on top of --max-evaluations)")
    parser.add_argument("--output", type=Path, default=None,
                        help="the results' file (default: docs/data/bayesian_<preset>_evals<N><tests>….json)")
    parser.add_argument("--report", action="store_true", help="print the table of the stored results")
    args = parser.parse_args()
    problems = args.problems or [(truth, seed) for truth in args.truths for seed in args.lab_seeds]
    out = ROOT / "docs" / "data" / (f"bayesian_{args.preset}_evals{args.max_evaluations}{tests_label(args)}"
                                    f"_scatter{args.scatter_points}{fidelity_label(args)}"
                                    f"{'_drawn' if args.problems else ''}{prior_label(args)}.json") \
        if args.output is None else args.output
    if args.report:
        runs = json.loads(out.read_text())["runs"]
    else:
        cache = CachedSimulations(ROOT / "var" / "bench-bayesian" / "simulations", SAMPLE_PRESETS[args.preset],
                                  parallel=args.parallel)
        runs = [run_one(cache, method, truth, seed, args) for truth, seed in problems for method in args.methods]
        out.write_text(json.dumps({"preset": args.preset, "max_evaluations": args.max_evaluations,
                                   "batch_size": args.batch_size, "runs": runs}, indent=1))
    print(markdown(runs) + unseen_markdown(runs))


if __name__ == "__main__":
    main()
