"""docs/extending.md's recipes, run: a new optimizer is one module plus one registry entry, and the API, the stored
request, the worker and the CLI take it with nothing else changed; a new executor is one factory in the worker's
registry."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from demcal.calibration import SimulatorUnavailable
from demcal.optimizers import OPTIMIZERS
from demcal.presets import SAMPLE_PRESETS, LoadingProtocol
from demcal.settings import Settings
from demcal.worker.__main__ import main as worker_main
from demcal.worker.executors import EXECUTORS, Executors, open_executors
from demcal.worker.simulator import YadeSimulator
from tests.fakes import FakeSimulator

ROOT = Path(__file__).resolve().parent.parent

# The recipe's module, read from docs/extending.md: the first Python block of its optimizer section.
RECIPES = (ROOT / "docs" / "extending.md").read_text()
RANDOM_SEARCH = RECIPES.split("## A new optimizer")[1].split("```python\n")[1].split("```")[0]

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
