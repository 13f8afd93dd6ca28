"""The preset's measured packing scatter, and how the surrogate pools it with a calibration's own measure."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import qmc

from demcal.calibration import CalibrationProblem
from demcal.presets import SAMPLE_PRESETS, BrazilianProtocol
from demcal.scatter_prior import ScatterPrior, scatter_prior_for
from demcal.surrogate import FeatureSpace, FeatureSurrogate, Observation

PEAK_1, PEAK_10, MODULUS_10 = ("σ3 = 1 MPa: peak_deviatoric_stress_mpa", "σ3 = 10 MPa: peak_deviatoric_stress_mpa",
                               "σ3 = 10 MPa: tangent_modulus_gpa")
VOLUMETRIC_1 = "σ3 = 1 MPa: volumetric_strain_at_peak_percent"


def prior(sds: dict[str, float], degrees_of_freedom: int = 12, correlation: float | None = None) -> ScatterPrior:
    names = tuple(sds)
    matrix = np.eye(len(names)) if correlation is None else \
        np.full((len(names), len(names)), correlation) + (1 - correlation) * np.eye(len(names))
    return ScatterPrior({}, {n: {"sd": sd, "relative": "volumetric" not in n, "degrees_of_freedom": degrees_of_freedom}
                             for n, sd in sds.items()}, names, matrix)


def test_tiny_and_small_have_their_measure_whatever_the_packing_seed_and_other_spheres_have_none():
    tiny = scatter_prior_for(replace(SAMPLE_PRESETS["tiny"], packing_seed=7))
    small = scatter_prior_for(SAMPLE_PRESETS["small"])
    assert tiny is not None and small is not None and tiny.extrapolated_from is small.extrapolated_from is None
    assert scatter_prior_for(replace(SAMPLE_PRESETS["tiny"], mean_radius_mm=1.0)) is None
    assert scatter_prior_for(replace(SAMPLE_PRESETS["tiny"], height_mm=10.0)) is None  # other proportions
    # Strength scatters less under confinement (more contacts carry the load), and every feature was measured.
    sd = {p: tiny.variance(f"σ3 = {p:g} MPa: peak_deviatoric_stress_mpa", 1.0)[0] ** 0.5 for p in (0, 1, 5, 10)}
    assert sd[0] > sd[1] > sd[5] > sd[10] > 0.01
    assert tiny.variance("Brazilian: tensile_strength_mpa", 10.0)[1] >= 40
    assert small.variance("σ3 = 10 MPa: peak_deviatoric_stress_mpa", 1.0)[1] >= 14


def test_the_measured_sizes_scatter_as_one_over_the_square_root_of_their_spheres():
    # What scaling a measure to another size rests on (demcal.scatter_prior, Notes): a specimen's sds shrink as
    # 1/√N from tiny to small, and the disc, the same 15 mm disc at both sizes, scatters alike.
    tiny, small = scatter_prior_for(SAMPLE_PRESETS["tiny"]), scatter_prior_for(SAMPLE_PRESETS["small"])
    compression = [n for n in small.scatter if n.startswith("σ3") and n in tiny.scatter]
    assert len(compression) >= 12
    log_ratio = np.mean([np.log(small.scatter[n]["sd"] / tiny.scatter[n]["sd"]) for n in compression])
    law = 0.5 * np.log(SAMPLE_PRESETS["tiny"].estimated_spheres() / SAMPLE_PRESETS["small"].estimated_spheres())
    assert abs(log_ratio - law) < 0.25
    disc = "Brazilian: tensile_strength_mpa"
    assert small.scatter[disc]["sd"] == pytest.approx(tiny.scatter[disc]["sd"], rel=0.15)


def test_an_unmeasured_size_of_the_same_spheres_gets_the_nearest_measure_scaled_to_its_spheres():
    small, medium = scatter_prior_for(SAMPLE_PRESETS["small"]), scatter_prior_for(SAMPLE_PRESETS["medium"])
    assert medium.extrapolated_from == small.geometry
    prism = (SAMPLE_PRESETS["small"].estimated_spheres() / SAMPLE_PRESETS["medium"].estimated_spheres()) ** 0.5
    variance, dof = medium.variance(PEAK_10, 100.0)
    assert variance ** 0.5 == pytest.approx(small.variance(PEAK_10, 100.0)[0] ** 0.5 * prism)
    assert dof == 5
    # Medium's disc is 22 mm across where small's is the protocol's smallest (15 mm): it scales by its own spheres.
    disc = "Brazilian: tensile_strength_mpa"
    discs = [SAMPLE_PRESETS[p].brazilian_disc(BrazilianProtocol()).estimated_spheres() for p in ("small", "medium")]
    assert medium.scatter[disc]["sd"] == pytest.approx(small.scatter[disc]["sd"] * (discs[0] / discs[1]) ** 0.5)
    assert medium.correlation((PEAK_10, PEAK_1))[1].tolist() == small.correlation((PEAK_10, PEAK_1))[1].tolist()
    # A prism smaller than tiny is scaled from tiny, upwards.
    narrow = scatter_prior_for(replace(SAMPLE_PRESETS["tiny"], width_mm=8.0, height_mm=16.0))
    assert narrow.extrapolated_from == scatter_prior_for(SAMPLE_PRESETS["tiny"]).geometry
    assert narrow.variance(PEAK_10, 1.0)[0] > scatter_prior_for(SAMPLE_PRESETS["tiny"]).variance(PEAK_10, 1.0)[0]


def test_a_feature_between_the_measured_pressures_is_interpolated_and_held_beyond_them():
    measured = prior({PEAK_1: 0.08, "σ3 = 5 MPa: peak_deviatoric_stress_mpa": 0.04, VOLUMETRIC_1: 0.2})
    assert measured.variance(PEAK_1, 100.0) == (pytest.approx(64.0), 12)
    assert measured.variance("σ3 = 3 MPa: peak_deviatoric_stress_mpa", 100.0)[0] == pytest.approx(36.0)
    assert measured.variance("σ3 = 20 MPa: peak_deviatoric_stress_mpa", 100.0)[0] == pytest.approx(16.0)
    # The volumetric strain at the peak changes sign: its sd is in its own unit, whatever the lab's value.
    assert measured.variance(VOLUMETRIC_1, -0.5)[0] == pytest.approx(0.04)
    assert measured.variance("σ3 = 1 MPa: tangent_modulus_gpa", 30.0) is None
    assert measured.variance("Brazilian: tensile_strength_mpa", 10.0) is None


def surrogate_of(space: FeatureSpace) -> FeatureSurrogate:
    """Two of 16 points on 3 packings, −3 %, 0, +3 % of every feature together (4 degrees of freedom)."""
    observations = []
    rng = np.random.default_rng(0)
    for k, x in enumerate(qmc.Sobol(2, seed=1).random(16) * 10):
        base = np.array([50.0 + 5 * x[0], 5.0 + x[1], 20.0 + 3 * x[0] + 2 * x[1]])
        if k < 2:
            packings = base * np.array([[0.97], [1.0], [1.03]])
            observations.append(Observation(tuple(x), packings.mean(axis=0), packings.var(axis=0, ddof=1), 3,
                                            packings))
        else:
            observations.append(Observation(tuple(x), base * (1 + 0.001 * rng.standard_normal(3))))
    return FeatureSurrogate([(0.0, 10.0), (0.0, 10.0)], space, seed=0).fit(observations)


def test_the_prior_and_the_calibrations_own_scatter_are_pooled_by_their_degrees_of_freedom():
    names, lab = (PEAK_1, PEAK_10, MODULUS_10), np.array([100.0, 10.0, 50.0])
    measured = prior({PEAK_1: 0.06, PEAK_10: 0.06}, degrees_of_freedom=12, correlation=0.2)
    alone = surrogate_of(FeatureSpace(names, (), (), lab, np.arange(3)))
    pooled = surrogate_of(FeatureSpace(names, (), (), lab, np.arange(3), scatter_prior=measured))
    assert np.allclose(alone.replicate_variance, (0.03 * lab) ** 2, rtol=1e-6)
    expected = (12 * 0.06**2 + 4 * 0.03**2) / 16 * lab[:2] ** 2
    assert np.allclose(pooled.replicate_variance[:2], expected, rtol=1e-6)
    # The modulus was not measured by the prior: the calibration's own measure alone.
    assert pooled.replicate_variance[2] == pytest.approx(alone.replicate_variance[2], rel=1e-6)
    # Between the features it measured, the prior's correlation replaces the few packings' (all but one there).
    assert alone.packing_correlation[0, 1] > 0.9
    assert pooled.packing_correlation[0, 1] == pytest.approx(0.2, abs=0.05)
    assert np.all(np.linalg.eigvalsh(pooled.packing_correlation) > 0)


def test_a_calibration_without_scatter_points_takes_the_prior_alone_and_the_problem_carries_it_to_its_space():
    measured = prior({PEAK_1: 0.05})
    space = FeatureSpace((PEAK_1,), (), (), np.array([80.0]), np.arange(1), scatter_prior=measured)
    design = qmc.Sobol(2, seed=2).random(16) * 10
    surrogate = FeatureSurrogate([(0.0, 10.0), (0.0, 10.0)], space, seed=0).fit(
        [Observation(tuple(x), np.array([50.0 + 3 * x[0] + x[1]])) for x in design])
    assert surrogate.replicate_variance[0] == pytest.approx((0.05 * 80.0) ** 2)
    assert surrogate.noise_variance[0] >= 2 * (0.05 * 80.0) ** 2 * (1 - 1e-9)  # a specimen's + the model's bias
    problem = CalibrationProblem([], {"em_gpa": (5.0, 120.0)}, scatter_prior=measured)
    assert problem.feature_space().scatter_prior is measured


@pytest.mark.parametrize(("sample", "measured"), [
    ({"preset": "tiny"}, True), ({"preset": "small"}, True), ({"preset": "medium"}, True),
    ({"width_mm": 10, "height_mm": 20, "mean_radius_mm": 1.0}, False)])
def test_the_worker_gives_a_job_its_samples_packing_scatter(sample, measured):
    import json

    from demcal.service.schemas import CalibrationRequest
    from demcal.worker.requests import job_from_request
    from tests.conftest import lab_test_json

    stored = CalibrationRequest.model_validate({
        "tests": [lab_test_json(1.0), lab_test_json(5.0)], "sample": sample,
        "parameters": {"em_gpa": {"lower": 5, "upper": 120}}}).to_stored()
    problem = job_from_request(json.loads(json.dumps(stored))).problem
    assert (problem.scatter_prior is not None) is measured
    assert (problem.feature_space().scatter_prior is not None) is measured
