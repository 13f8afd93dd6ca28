"""docs/extending.md's recipes, run: a new optimizer is one module plus one registry entry, and the API, the stored
request, the worker and the CLI take it with nothing else changed; a new executor is one factory in the worker's
registry; a lab-test type with a simulation of its own is one module plus one registry entry in the core, and its
simulation one entry in the worker's registry."""

import importlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from demcal.bonds import bond_warnings
from demcal.calibration import CalibrationProblem, SimulatorUnavailable, calibrate, evaluate_microparameters
from demcal.labtests import SIMULATED_TEST_TYPES, simulated_test_from_dict
from demcal.optimizer import OptimizerSettings
from demcal.optimizers import OPTIMIZERS
from demcal.parameters import complete_microparameters
from demcal.presets import SAMPLE_PRESETS, LoadingProtocol
from demcal.settings import Settings
from demcal.surrogate import FeatureSpace
from demcal.worker.__main__ import main as worker_main
from demcal.worker.executors import EXECUTORS, Executors, open_executors
from demcal.worker.simulations import Simulation
from demcal.worker.simulator import YadeSimulator
from tests import fakes
from tests.fakes import FakeSimulator, lab_tests

ROOT = Path(__file__).resolve().parent.parent

# The recipe's module, read from docs/extending.md: the first Python block of its optimizer section.
RECIPES = (ROOT / "docs" / "extending.md").read_text()
RANDOM_SEARCH = RECIPES.split("## A new optimizer")[1].split("```python\n")[1].split("```")[0]
# And the first Python block of the section on a lab-test type with a simulation of its own: its module.
POINT_LOAD = RECIPES.split("## A lab-test type with a simulation of its own")[1].split("```python\n")[1] \
    .split("```")[0]

# What a process does with the module and its registry entry, before the API's and the storage's models are built.
CHECKS = '''
import json, sys
from demcal.optimizers import OPTIMIZERS, OptimizerMethod
from random_search import RandomSearch, RandomSearchSettings
OPTIMIZERS["random"] = OptimizerMethod(RandomSearch, RandomSearchSettings, "uniform draws around the start")

from pydantic import ValidationError
from demcal.calibration import calibrate
from demcal.cli.__main__ import main
from demcal.service.schemas import CalibrationRequest
from demcal.worker.requests import job_from_request
from tests.conftest import lab_test_json
from tests.fakes import FakeSimulator

request = {"tests": [lab_test_json(1.0), lab_test_json(5.0)], "sample": {"preset": "tiny"},
           "parameters": {"em_gpa": {"lower": 5, "upper": 120, "start": 38.9}}}
out = {}
for name, optimizer in {"own": {"method": "random", "spread": 0.25, "max_evaluations": 6},
                        "gsa's": {"method": "random", "max_chains": 3},
                        "its with gsa": {"spread": 0.25}, "out of range": {"method": "random", "spread": 2}}.items():
    try:
        stored = CalibrationRequest.model_validate({**request, "optimizer": optimizer}).to_stored()
    except ValidationError as error:
        out[name] = [e["msg"] for e in error.errors()]
        continue
    job = job_from_request(json.loads(json.dumps(stored)))
    records = []
    calibrate(job.problem, FakeSimulator(), job.run_settings(0), records.append, start=job.run_start(0))
    out[name] = {"stored": stored["optimizer"], "spread": job.settings.method_settings.spread,
                 "evaluations": len(records), "em_gpa": [r.parameters["em_gpa"] for r in records]}
try:
    main(["submit", "lab.csv", "--free", "em:1:2", "--method", "nope"])
except SystemExit:
    pass
print(json.dumps(out))
'''


def test_a_new_optimizer_is_one_module_and_one_registry_entry(tmp_path):
    (tmp_path / "random_search.py").write_text(RANDOM_SEARCH)
    environment = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)]),
                   "DEMCAL_API_KEY": "unused", "COLUMNS": "400"}
    result = subprocess.run([sys.executable, "-c", CHECKS], capture_output=True, text=True, cwd=tmp_path,
                            env=environment, timeout=120)
    assert result.returncode == 0, result.stderr
    out = json.loads(result.stdout.splitlines()[-1])
    own = out["own"]
    assert own["stored"]["method"] == "random" and own["stored"]["spread"] == 0.25 == own["spread"]
    assert "visiting_q" not in own["stored"] and own["evaluations"] == 6
    # Its draws span a quarter of the bounds around the start, 38.9 GPa: 38.9 ± 14.375.
    assert own["em_gpa"][0] == 38.9 and all(24.5 <= v <= 53.3 for v in own["em_gpa"])
    assert out["gsa's"] == ["Value error, max_chains is a setting of gsa, not of random (the settings of random "
                            "beyond the common ones: spread)"]
    assert out["its with gsa"] == ["Value error, spread is a setting of random, not of gsa (the settings of gsa "
                                   "beyond the common ones: visiting_q, acceptance_q, initial_temperature, "
                                   "max_chains)"]
    assert out["out of range"] == ["Input should be less than or equal to 1"]
    known = ", ".join(f"'{name}'" for name in [*OPTIMIZERS, "random"])
    assert f"(choose from {known})" in result.stderr


def test_the_executor_kind_is_the_settings_and_local_runs_within_its_process_budget(tmp_path):
    settings = Settings(max_parallel_simulations=3, work_dir=tmp_path / "work", packing_cache_dir=tmp_path / "p")
    assert settings.executor_kind() == "local"
    assert Settings(dask_scheduler="tcp://127.0.0.1:1").executor_kind() == "dask"
    assert Settings(executor="local", dask_scheduler="tcp://127.0.0.1:1").executor_kind() == "local"
    local = open_executors(settings)
    assert local.description == "local Yade processes, 3 at once"
    simulator = local.make_simulator(SAMPLE_PRESETS["tiny"], LoadingProtocol())
    assert isinstance(simulator, YadeSimulator) and simulator.max_parallel_simulations == 3


def test_an_unknown_executor_is_named_with_the_known_ones():
    with pytest.raises(ValueError, match="unknown executor 'slurm' \\(DEMCAL_EXECUTOR\\); known: local, dask"):
        open_executors(Settings(executor="slurm"))


def test_the_dask_executor_needs_a_scheduler():
    with pytest.raises(SimulatorUnavailable, match="DEMCAL_DASK_SCHEDULER"):
        open_executors(Settings(executor="dask"))


def test_a_registered_executor_runs_the_workers_jobs(client, sessions, valid_request, database_url, monkeypatch):
    # One factory in EXECUTORS, named by DEMCAL_EXECUTOR: the worker's main loop runs its jobs with it.
    simulator, closed = FakeSimulator(), []
    monkeypatch.setitem(EXECUTORS, "fake", lambda settings: Executors(lambda sample, loading: simulator,
                                                                      "the tests' fake", lambda: closed.append(1)))
    monkeypatch.setattr("demcal.worker.__main__.get_settings",
                        lambda: Settings(database_url=database_url, executor="fake"))
    monkeypatch.setattr("signal.signal", lambda signum, handler: None)
    location = client.post("/calibrations", json=valid_request).headers["location"]
    worker_main(["--once"])
    assert client.get(location).json()["status"] == "succeeded"
    assert len(simulator.calls) == 3 and closed == [1]



def test_the_dask_executor_runs_as_many_at_once_as_the_cluster_has_threads(tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=3, processes=False, dashboard_address=None,
                                  scheduler_port=0) as cluster:
        dask = open_executors(Settings(dask_scheduler=cluster.scheduler_address, work_dir=tmp_path / "work"))
        try:
            assert dask.description == f"Dask scheduler {cluster.scheduler_address} (2 workers)"
            assert dask.make_simulator(SAMPLE_PRESETS["tiny"], LoadingProtocol()).max_parallel_simulations == 6
        finally:
            dask.close()


@pytest.fixture
def point_load(tmp_path, monkeypatch):
    """The recipe's module, imported, and its registry entry."""
    (tmp_path / "point_load.py").write_text(POINT_LOAD)
    monkeypatch.syspath_prepend(str(tmp_path))
    module = importlib.import_module("point_load")
    monkeypatch.setitem(SIMULATED_TEST_TYPES, module.PointLoadTest.test_type, module.PointLoadTest)
    yield module.PointLoadTest
    sys.modules.pop("point_load", None)


def analytic_point_load_index(microparameters, replicate=0):
    """The fake's point load core: Is(50) follows the bond tensile strength, ±3 % between packings."""
    return 0.1 * microparameters["t_mpa"] * (1.0 + 0.03 * (-1) ** replicate * ((replicate + 1) // 2))


def test_a_simulated_test_type_is_one_module_and_one_registry_entry(point_load):
    def core(microparameters, replicate):
        return point_load.read_output({"point_load_index_mpa": analytic_point_load_index(microparameters, replicate)})

    simulator = FakeSimulator(simulations={**fakes.SIMULATIONS, point_load.simulation: core})
    truth, near = complete_microparameters({}), complete_microparameters({"t_mpa": 6.0})
    lab = lab_tests(truth, (5.0,))
    specimens = [point_load(0.5), point_load(0.56)]
    record = evaluate_microparameters(lab, simulator, near, {}, 0, replicates=2, simulated_tests=specimens)
    # Its simulation runs once per packing, after the compression runs, and both specimens are scored on it.
    assert [(o.simulation, o.replicate) for o in record.outcomes] == [(None, 0), (None, 1), ("point_load", 0),
                                                                    ("point_load", 1)]
    simulated = [analytic_point_load_index(near, r) for r in (0, 1)]
    terms = [((np.mean(simulated) - s.point_load_index_mpa) / s.point_load_index_mpa) ** 2 for s in specimens]
    assert [s.r2 for s in record.simulated_scores] == pytest.approx(terms)
    assert record.simulated_scores[0].simulated == {"point_load_index_mpa": pytest.approx(np.mean(simulated))}
    # Each specimen weighs 0.5 (its `weight`), the compression test its two curve pairs' 1.
    assert record.r2 == pytest.approx((record.scores[0].r2 + 0.5 * sum(terms)) / 2.0)
    # The replicate noise counts its packings' scatter, the lab noise its specimens'.
    pairwise = np.mean([((b - a) / a) ** 2 for a, b in (simulated, simulated[::-1])])
    without = evaluate_microparameters(lab, simulator, near, {}, 0, replicates=2)
    assert record.replicate_noise == pytest.approx((without.replicate_noise + 2 * 0.5 * pairwise) / 2.0)
    problem = CalibrationProblem(lab, {"t_mpa": (1.0, 13.0)}, simulated_tests=specimens)
    assert problem.lab_noise == pytest.approx(np.mean([(0.06 / 0.5) ** 2, (0.06 / 0.56) ** 2]))
    # The surrogate has its feature; a stored specimen reads back through the registry.
    space = FeatureSpace.of(lab, specimens)
    assert space.names[-1] == "Point load test: point_load_index_mpa"
    assert list(space.lab_values[-2:]) == [0.5, 0.56]
    assert simulated_test_from_dict(specimens[1].to_dict()) == specimens[1]
    # A failed run is named by its label.
    failing = FakeSimulator(lambda m: "Yade exited with code 3", simulations=simulator.simulations)
    failed = evaluate_microparameters(lab, failing, near, {}, 0, simulated_tests=specimens)
    assert failed.r2 is None and failed.simulated_scores == [None, None]
    assert "Point load test: Yade exited with code 3" in failed.failure
    # The bond warning names its samples.
    losing = FakeSimulator(bonds_intact=10, simulations=simulator.simulations)
    warnings = bond_warnings(evaluate_microparameters(lab, losing, near, {}, 0, simulated_tests=specimens), 0)
    assert sorted(warnings) == ["Point load cores lose most bonds before loading",
                                "σ3 = 5 MPa: samples lose most bonds before loading"]
    # A calibration finds the bond strength it measures (the fake's curves feel t through εv only).
    lab_specimen = point_load(analytic_point_load_index(truth))
    result = calibrate(CalibrationProblem(lab, {"em_gpa": (5.0, 120.0), "t_mpa": (1.0, 13.0)},
                                          simulated_tests=[lab_specimen]),
                       simulator, OptimizerSettings(max_evaluations=150, seed=3))
    assert result.best_x[1] == pytest.approx(truth["t_mpa"], rel=0.05)


POINT_LOAD_SCRIPT = """
import json, sys
document = json.load(open(sys.argv[1]))
json.dump({"point_load_index_mpa": 0.1 * document["t_mpa"], "diagnostics": {"seed": document["seed"]}},
          open(sys.argv[2], "w"))
"""


def test_the_worker_runs_a_registered_simulation_by_its_name(point_load, tmp_path):
    # A stand-in script in the interpreter's place of Yade: the worker's entry is its script, input and reader.
    script = tmp_path / "point_load_script.py"
    script.write_text(POINT_LOAD_SCRIPT)
    entry = Simulation(script, lambda microparameters, sample, loading, packings:
                       {"t_mpa": microparameters["t_mpa"], "seed": sample.packing_seed}, point_load.read_output)
    simulator = YadeSimulator(SAMPLE_PRESETS["tiny"], simulations={point_load.simulation: entry},
                              yade_python=sys.executable, work_dir=tmp_path / "work",
                              packing_cache_dir=tmp_path / "packings")
    outcomes = simulator(complete_microparameters({"t_mpa": 7.0}), [], 2, simulations=[point_load.simulation])
    seed = SAMPLE_PRESETS["tiny"].packing_seed
    assert [(o.simulation, o.replicate, o.failure, o.diagnostics) for o in outcomes] == [
        ("point_load", 0, None, {"seed": seed}), ("point_load", 1, None, {"seed": seed + 1})]
    assert [o.curves for o in outcomes] == [point_load(pytest.approx(0.7))] * 2
    (unknown,) = simulator(complete_microparameters({}), [], 1, simulations=["brazilian"])
    assert unknown.simulation == "brazilian" and unknown.curves is None
    assert unknown.failure == "no simulation 'brazilian' on this worker (it runs: point_load)"

