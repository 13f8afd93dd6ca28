"""The cost law against the measured simulations, and the estimate's arithmetic on toy schedules."""

import json
from pathlib import Path

import pytest

from demcal.cost import calibration_cost, simulation_core_seconds
from demcal.presets import SAMPLE_PRESETS, SampleGeometry

TINY, SMALL = SAMPLE_PRESETS["tiny"], SAMPLE_PRESETS["small"]


MEASURED = json.loads((Path(__file__).parents[2] / "docs" / "data" / "test_type_costs.json").read_text())["runs"]


@pytest.mark.parametrize("run", MEASURED, ids=lambda r: f"{r['preset']}, {r['test']}")
def test_the_law_gives_back_the_measured_yade_cpu(run):
    # bench/test_type_costs.py's runs, which the law's constants were read from: within a quarter for the
    # compression tests; the discs cost a second or so, mostly the process's own start.
    pressure = run["confining_pressure_mpa"]
    tolerance = 0.25 if pressure is not None else 0.6
    estimated = simulation_core_seconds(SAMPLE_PRESETS[run["preset"]], pressure)
    assert estimated == pytest.approx(run["cpu_seconds"], rel=tolerance)


def test_a_higher_confinement_and_a_bigger_sample_cost_more():
    seconds = simulation_core_seconds
    assert seconds(TINY, 1.0) < seconds(TINY, 5.0) < seconds(TINY, 10.0) < seconds(TINY, 20.0)
    assert seconds(TINY, 5.0) < seconds(SMALL, 5.0) < seconds(SAMPLE_PRESETS["paper"], 5.0)


def test_rounds_of_points_share_the_wall_time_and_not_the_core_hours():
    one = SampleGeometry(10.0, 20.0, 0.4)
    seconds = simulation_core_seconds(one, 5.0)
    sequential = calibration_cost(one, [5.0], False, 1, evaluations=12, points_per_round=1, parallel_simulations=4)
    assert sequential.simulations == 12
    assert sequential.core_hours == pytest.approx(12 * seconds / 3600)
    assert sequential.wall_hours == pytest.approx(12 * seconds / 3600)  # one simulation at a time: no gain from 4
    batched = calibration_cost(one, [5.0], False, 1, evaluations=12, points_per_round=4, parallel_simulations=4)
    assert batched.core_hours == pytest.approx(sequential.core_hours)
    assert batched.wall_hours == pytest.approx(3 * seconds / 3600)  # 3 rounds of 4 at once
    crowded = calibration_cost(one, [5.0], False, 1, evaluations=12, points_per_round=4, parallel_simulations=2)
    assert crowded.wall_hours == pytest.approx(6 * seconds / 3600)  # each round in two waves
    scattered = calibration_cost(one, [5.0], False, 1, evaluations=12, points_per_round=4, parallel_simulations=4,
                                 extra_point_packings=4)
    assert scattered.simulations == 16 and scattered.core_hours == pytest.approx(16 * seconds / 3600)
    assert "core-hours in 16 simulations" in scattered.sentence()
