"""The Yade triaxial test itself, at the tiny preset: does it behave like rock?"""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest

from demcal.parameters import complete_microparameters
from demcal.presets import SAMPLE_PRESETS
from demcal.worker.simulator import YadeSimulator
from tests.samples import PIPELINE_SAMPLE

# One xdist worker runs the whole module (--dist loadgroup): its module fixtures simulate once, not on each worker.
pytestmark = [pytest.mark.yade, pytest.mark.xdist_group("yade_scripts_triaxial")]
TABLE_3_2 = complete_microparameters({})


@pytest.fixture(scope="module")
def simulator(packing_cache):
    return YadeSimulator(SAMPLE_PRESETS["tiny"], work_dir=packing_cache / "work", packing_cache_dir=packing_cache)


@pytest.fixture(scope="module")
def table32_runs(simulator):
    outcomes = simulator(TABLE_3_2, [1.0, 10.0])
    for outcome in outcomes:
        assert outcome.failure is None, outcome.log_tail
    return outcomes


def test_strength_grows_with_confinement(table32_runs):
    low, high = table32_runs
    assert high.diagnostics["peak_deviatoric_stress_mpa"] > 1.3 * low.diagnostics["peak_deviatoric_stress_mpa"]


def test_softening_after_the_peak_and_compaction_then_dilation(table32_runs):
    for outcome in table32_runs:
        curves, diagnostics = outcome.curves, outcome.diagnostics
        assert diagnostics["stop_reason"] == "post_peak_drop"
        peak = int(np.argmax(curves.deviatoric_stress_mpa))
        assert 0 < peak < len(curves.deviatoric_stress_mpa) - 1
        assert curves.deviatoric_stress_mpa[-1] < 0.95 * curves.deviatoric_stress_mpa[peak]
        assert curves.axial_strain[0] == 0.0 and np.all(np.diff(curves.axial_strain) > 0)
        most_compacted = int(np.argmax(curves.volumetric_strain))
        assert curves.volumetric_strain[most_compacted] > 0.0
        assert curves.volumetric_strain[-1] < curves.volumetric_strain[most_compacted]


def test_bonds_survive_confinement_and_break_in_failure(table32_runs):
    for outcome in table32_runs:
        d = outcome.diagnostics
        assert d["bonds_created"] > 5 * d["spheres"]  # γint = 1.5 gives a dense bond network
        assert d["bonds_at_loading_start"] >= 0.95 * d["bonds_created"]
        assert d["bonds_at_end"] < d["bonds_at_loading_start"]
        assert d["confinement_converged"] and d["time_step_s"] > 0


def test_single_threaded_runs_are_deterministic(simulator, table32_runs):
    (again,) = simulator(TABLE_3_2, [1.0])
    first = table32_runs[0]
    assert again.diagnostics["packing_cache_hit"]
    for name, values in first.curves.to_lists().items():
        assert getattr(again.curves, name).tolist() == values


def test_parallel_runs_build_a_missing_packing_once_and_a_corrupted_one_again(tmp_path):
    # The pipeline's 164-sphere prism: this is about the cache, not the rock.
    fresh = YadeSimulator(PIPELINE_SAMPLE, work_dir=tmp_path / "work", packing_cache_dir=tmp_path / "packings")
    outcomes = fresh(TABLE_3_2, [1.0, 2.0])
    assert sorted(o.diagnostics["packing_cache_hit"] for o in outcomes) == [False, True]
    # The build's CPU is the builder's alone; the one that waited for it spent none on it.
    built, waited = sorted(outcomes, key=lambda o: o.diagnostics["packing_cache_hit"])
    assert 0 < built.diagnostics["packing_cpu_seconds"] <= built.diagnostics["cpu_seconds"]
    assert waited.diagnostics["packing_cpu_seconds"] == 0
    assert outcomes[0].diagnostics["spheres"] == outcomes[1].diagnostics["spheres"]
    (cached,) = (tmp_path / "packings").glob("packing-*.json")
    cached.write_text(cached.read_text()[:1000])  # a write cut short
    (rebuilt,) = fresh(TABLE_3_2, [1.0])
    assert rebuilt.failure is None and not rebuilt.diagnostics["packing_cache_hit"]
    assert json.loads(cached.read_text())["spheres"]  # written whole again
    # The same packing again: the same curves as the first run on it.
    first = next(o for o in outcomes if o.confining_pressure_mpa == 1.0)
    assert rebuilt.curves.to_lists() == first.curves.to_lists()
    (again,) = fresh(TABLE_3_2, [1.0])
    assert again.diagnostics["packing_cache_hit"]


@pytest.fixture(scope="module")
def unconfined_run(simulator):
    (outcome,) = simulator(TABLE_3_2, [0.0])
    assert outcome.failure is None, outcome.log_tail
    return outcome


def test_unconfined_compression_peaks_softens_and_dilates(unconfined_run, table32_runs):
    curves, diagnostics = unconfined_run.curves, unconfined_run.diagnostics
    assert diagnostics["confinement_iterations"] == 0 and diagnostics["stop_reason"] == "post_peak_drop"
    peak = int(np.argmax(curves.deviatoric_stress_mpa))
    assert 0 < peak < len(curves.axial_strain) - 1
    assert curves.deviatoric_stress_mpa[-1] < 0.6 * curves.deviatoric_stress_mpa[peak]  # brittle: the 50 % rule
    most_compacted = int(np.argmax(curves.volumetric_strain))
    assert curves.volumetric_strain[most_compacted] > 0.0
    assert curves.volumetric_strain[-1] < 0.0  # the free sides let a UCS sample dilate past its start volume
    assert diagnostics["peak_deviatoric_stress_mpa"] < table32_runs[0].diagnostics["peak_deviatoric_stress_mpa"]
    assert diagnostics["bonds_at_loading_start"] == diagnostics["bonds_created"]
    assert diagnostics["bonds_at_end"] < 0.8 * diagnostics["bonds_created"]


def checkpointing(directory, iterations_per_save=200):
    """The pipeline prism (164 spheres), saving every ~200 iterations: a 4,000-iteration run saves ~20 times."""
    return YadeSimulator(PIPELINE_SAMPLE, work_dir=directory / "work", packing_cache_dir=directory / "packings",
                         checkpoint_sphere_iterations=164 * iterations_per_save)


def saves_in(directory):
    """The saves, not the lock files (which stay: another run may be waiting on one)."""
    return sorted(p for p in (directory / "packings" / "checkpoints").glob("*") if p.suffix != ".lock")


@pytest.mark.parametrize("pressure", [1.0, 0.0])
def test_a_run_cut_by_the_workers_end_goes_on_from_its_last_save_bit_for_bit(tmp_path, pressure):
    reference = checkpointing(tmp_path / "reference")
    (whole,) = reference(TABLE_3_2, [pressure])
    assert whole.failure is None, whole.log_tail
    assert whole.diagnostics["checkpoint_saves"] > 5 and whole.diagnostics["resumed_at_iteration"] is None
    assert saves_in(tmp_path / "reference") == []  # cleared on success

    cut = checkpointing(tmp_path / "cut")
    threading.Thread(target=lambda: cut_after_saves(cut, tmp_path / "cut", 3), daemon=True).start()
    (stopped,) = cut(TABLE_3_2, [pressure])
    assert stopped.failure is not None and saves_in(tmp_path / "cut")  # the worker's end keeps the save

    (resumed,) = checkpointing(tmp_path / "cut")(TABLE_3_2, [pressure])  # a new worker, the same folders
    assert resumed.failure is None, resumed.log_tail
    assert resumed.diagnostics["resumed_at_iteration"] > 0
    assert resumed.curves.to_lists() == whole.curves.to_lists()
    assert resumed.diagnostics["checkpoint_saves"] == whole.diagnostics["checkpoint_saves"]
    assert saves_in(tmp_path / "cut") == []


def cut_after_saves(simulator, directory, saves):
    """Shut the simulator down (as the worker's SIGTERM does) once the run has saved `saves` times."""
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        for state in (directory / "packings" / "checkpoints").glob("*.json"):
            try:
                if json.loads(state.read_text())["saves"] >= saves:
                    simulator.terminate_all()
                    return
            except (ValueError, OSError):
                pass  # being replaced
        time.sleep(0.05)


def test_an_unreadable_save_is_said_and_the_run_starts_again(tmp_path):
    simulator = checkpointing(tmp_path)
    (whole,) = simulator(TABLE_3_2, [1.0])
    cut = checkpointing(tmp_path)
    threading.Thread(target=lambda: cut_after_saves(cut, tmp_path, 2), daemon=True).start()
    cut(TABLE_3_2, [1.0])
    # The save a resume reads is the one its state names (a cut during a save may leave the previous scene too).
    (state,) = (tmp_path / "packings" / "checkpoints").glob("*.json")
    scene = state.parent / json.loads(state.read_text())["scene"]
    scene.write_bytes(scene.read_bytes()[:100])  # a write cut short
    (again,) = checkpointing(tmp_path)(TABLE_3_2, [1.0])
    assert again.failure is None and again.diagnostics["resumed_at_iteration"] is None
    assert again.curves.to_lists() == whole.curves.to_lists()  # from the start, the same run


def test_a_run_stopped_by_the_simulator_itself_leaves_no_save(tmp_path):
    simulator = checkpointing(tmp_path)
    saved = []

    def stop_once_saved(outcomes) -> bool:  # told at every streamed point
        saved.extend(p for p in saves_in(tmp_path) if p.suffix == ".json")
        return bool(saved)

    (stopped,) = simulator(TABLE_3_2, [10.0], stop_early=stop_once_saved)
    assert stopped.stopped_early and saved  # it had saved before it was stopped
    assert saves_in(tmp_path) == []  # asked again, it starts afresh


def test_two_runs_of_the_same_input_at_once_are_the_same_run(tmp_path):
    reference = checkpointing(tmp_path / "reference")
    (alone,) = reference(TABLE_3_2, [1.0])
    together = checkpointing(tmp_path / "together")
    together(TABLE_3_2, [0.0])  # the packing, built
    first, second = together(TABLE_3_2, [1.0], replicates=[0, 0])  # the same input twice, at once
    assert first.failure is None and second.failure is None, first.log_tail + second.log_tail
    assert first.curves.to_lists() == second.curves.to_lists() == alone.curves.to_lists()
    assert saves_in(tmp_path / "together") == []


def test_a_packing_build_cut_by_the_workers_end_goes_on_from_its_last_save_bit_for_bit(tmp_path):
    """The build saves beside its cache file (packing-<key>.json.partial.*), every ~100 iterations here."""
    (checkpointing(tmp_path / "reference", 100))(TABLE_3_2, [0.0])
    (built,) = (tmp_path / "reference" / "packings").glob("packing-*.json")

    cut = checkpointing(tmp_path / "cut", 100)
    packings = tmp_path / "cut" / "packings"

    def cut_once_saved():
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not list(packings.glob("*.partial.json")):
            time.sleep(0.02)
        cut.terminate_all()

    threading.Thread(target=cut_once_saved, daemon=True).start()
    (stopped,) = cut(TABLE_3_2, [0.0])
    assert stopped.failure is not None and list(packings.glob("*.partial.json"))
    (resumed,) = checkpointing(tmp_path / "cut", 100)(TABLE_3_2, [0.0])
    assert resumed.failure is None and not [p for p in packings.glob("*.partial.*") if p.suffix != ".lock"]
    assert (packings / built.name).read_text() == built.read_text()
