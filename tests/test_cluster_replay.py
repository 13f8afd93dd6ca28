"""bench/cluster_replay.py's discrete-event replay on toy schedules whose wall time is worked out by hand, and the
paper-size schedules it builds."""

import math
from dataclasses import replace

import pytest

from bench.cluster_replay import (
    REPLICATES,
    TESTS,
    Overheads,
    Simulation,
    measured_inputs,
    method_rounds,
    overheads,
    replay,
    schedule,
)
from demcal.presets import SAMPLE_PRESETS


def sims(*durations: float, packing: str | None = None) -> list[Simulation]:
    return [Simulation(d, packing) for d in durations]


def test_two_rounds_on_two_cores():
    # Round 1: 3 on core 0 (0–3), 1 on core 1 (0–1), 1 on core 1 (1–2): 3. Round 2: 2 on core 0, core 1 unused: 2.
    result = replay([sims(3, 1, 1), sims(2)], cores=2)
    assert result.wall_seconds == 5.0 and result.rounds == 2 and result.tasks == 4
    assert result.useful_core_seconds == 7.0 and result.efficiency == pytest.approx(0.7)
    assert result.unused_core_seconds == 2.0  # core 1 in round 2
    assert result.tail_core_seconds == 1.0  # core 1 waits from 2 to 3 in round 1


def test_submission_order_against_longest_first():
    # In order: 1 and 1 at once, then 3 on the core free at 1: 4. Longest first: 3 beside 1 then 1: 3.
    assert replay([sims(1, 1, 3)], cores=2).wall_seconds == 4.0
    assert replay([sims(1, 1, 3)], cores=2, longest_first=True).wall_seconds == 3.0


def test_more_cores_than_simulations_waits_for_the_slowest():
    result = replay([sims(5, 3, 1)], cores=8)
    assert result.wall_seconds == 5.0
    assert result.unused_core_seconds == 5 * 5.0 and result.tail_core_seconds == (5 - 3) + (5 - 1)
    assert result.efficiency == pytest.approx(9 / 40)


def test_a_packing_is_built_once_and_the_overheads_add_up():
    costs = Overheads(startup_seconds=0.5, scheduler_seconds=0.25, packing_build_seconds={"a": 1.0},
                      round_seconds=0.5)
    # Round 1: both tasks reach their packing at 0.75; the first builds it until 1.75, the second waits for it;
    # both end at 3.75. Round 2 starts at 4.25, finds the packing built: 4.25 + 0.75 + 2 = 7.
    result = replay([sims(2, 2, packing="a"), sims(2, packing="a")], cores=2, overheads=costs)
    assert result.wall_seconds == 7.0
    assert result.useful_core_seconds == 6.0
    assert result.task_overhead_core_seconds == 3 * 0.75
    assert result.packing_core_seconds == 1.0 + 1.0  # the build, and the other task's wait
    assert result.optimizer_core_seconds == 2 * 0.5
    assert result.unused_core_seconds == 2.75 and result.tail_core_seconds == 0.0
    parts = (result.useful_core_seconds + result.task_overhead_core_seconds + result.packing_core_seconds
             + result.optimizer_core_seconds + result.unused_core_seconds + result.tail_core_seconds)
    assert parts == 2 * result.wall_seconds


def test_a_cache_per_node_builds_again_on_another_node():
    rounds = [sims(1, packing="a"), sims(1, 1, packing="a")]
    shared = replay(rounds, cores=2, overheads=Overheads(packing_build_seconds={"a": 2.0}))
    per_core = replay(rounds, cores=2, overheads=Overheads(packing_build_seconds={"a": 2.0}, node_cores=1))
    assert shared.wall_seconds == 3.0 + 1.0  # built once, in round 1
    assert per_core.wall_seconds == 3.0 + 3.0  # core 1 builds its own in round 2
    assert per_core.packing_core_seconds == 2 * shared.packing_core_seconds


def test_the_paper_schedules_have_the_workers_shape():
    inputs = measured_inputs()
    gsa, q = method_rounds("gsa", 64, inputs)
    assert q == 1 and len(gsa) == inputs.gsa_evaluations == 68 and gsa[0] == [REPLICATES]
    bayesian, q = method_rounds("bayesian", 64, inputs)
    assert q == 64 // (len(TESTS) * REPLICATES) == 6
    assert bayesian[0] == [3, 3, 2, 2, 2, 2]  # the two scatter points on 3 packings, as in the design's first round
    assert len(bayesian) == 2 + 2  # the 12-point design, then the measured 12 evaluations in rounds of 6
    assert method_rounds("bayesian", 2, inputs)[1] == 1  # 10 simulations a point: q = 1 below 20 cores
    first = schedule([[REPLICATES]], inputs)[0]
    assert [s.packing for s in first] == ["prism 1", "prism 2"] * 4 + ["disc 1", "disc 2"]


def test_gsa_on_more_cores_than_a_point_takes_its_slowest_test_per_evaluation():
    """With a core for every simulation, each evaluation lasts its slowest test plus the per-task overheads, the
    first also the prism's packing build (its 10 MPa task waits for the 1 MPa task's build)."""
    inputs = measured_inputs()
    result = replay(schedule(method_rounds("gsa", 16, inputs)[0], inputs), 16, overheads(inputs))
    per_task = inputs.startup_seconds + inputs.scheduler_seconds
    slowest = inputs.simulation_core_seconds["10"]
    expected = 68 * (per_task + slowest) + inputs.packing_build_seconds["prism"] + 67 * inputs.round_seconds
    assert math.isclose(result.wall_seconds, expected, rel_tol=1e-12)


def test_two_fidelities_add_the_cheap_samples_rounds_at_their_own_cost_and_packings():
    """At 64 cores without spreads the two phases' walls add up: each cheap round lasts the cheap sample's 10 MPa
    test, each of the paper prism's its own, and each phase's first round waits for its own packing's build."""
    from bench.cluster_replay import cheap_inputs, replay_two_fidelities

    inputs = measured_inputs()
    cheap = cheap_inputs(inputs, 0.5)
    # Half the prism in each dimension: an eighth of the spheres over half the height, 1/16 of each test's
    # sphere-iterations, at the cost per sphere-iteration of the smaller scene.
    from demcal.cost import microseconds_per_sphere_iteration
    paper = SAMPLE_PRESETS["paper"]
    half = paper.scaled(0.5)
    ratio = half.estimated_spheres() / paper.estimated_spheres() * 0.5 * \
        microseconds_per_sphere_iteration(half.estimated_spheres()) / \
        microseconds_per_sphere_iteration(paper.estimated_spheres())
    for test, seconds in inputs.simulation_core_seconds.items():
        if test != "brazilian":
            assert cheap.simulation_core_seconds[test] / seconds == pytest.approx(ratio, rel=0.05), test
    assert cheap.packing_build_seconds["prism"] == pytest.approx(
        inputs.packing_build_seconds["prism"] * (1 / 8) ** inputs.packing_build_exponent, rel=0.01)
    still = replace(inputs, point_cv=0.0, packing_cv=0.0)
    wall = replay_two_fidelities(64, still, 0.5, 24, 1, spread_seeds=1)
    # 24 cheap points are 4 rounds of q = 6, then the paper prism's 6-point design and one round: 2 rounds.
    per_task = inputs.startup_seconds + inputs.scheduler_seconds
    expected = (4 * (per_task + cheap.simulation_core_seconds["10"]) + cheap.packing_build_seconds["prism"]
                + 2 * (per_task + inputs.simulation_core_seconds["10"]) + inputs.packing_build_seconds["prism"]
                + 4 * inputs.round_seconds) / 3600
    assert math.isclose(wall, expected, rel_tol=0.02), (wall, expected)
