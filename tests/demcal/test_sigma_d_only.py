"""Lab tests without a volumetric strain (σd–εa alone, as published curves often are): R2 scores their σd–εa pair
at half a test's weight, early stopping bounds them alike, the surrogate leaves out their εv at the peak, and a
calibration runs on them."""

from dataclasses import replace

import numpy as np
import pytest

from demcal.calibration import CalibrationProblem, calibrate, evaluate_microparameters
from demcal.curves import LabTest
from demcal.early_stopping import r2_lower_bound, score_lower_bound
from demcal.labtests import BrazilianTest
from demcal.labtests.brazilian import score_brazilian
from demcal.macro import properties_of_test
from demcal.objective import (
    LabTestWeights,
    ObjectiveSettings,
    objective_value,
    pairwise_r2,
    pre_peak_end,
    r2_curve,
    score_test,
)
from demcal.optimizer import OptimizerSettings
from demcal.parameters import complete_microparameters
from demcal.surrogate import COMPRESSION_FEATURES, FeatureSpace, compression_features
from tests.fakes import FakeSimulator, analytic_curves

TRUTH = complete_microparameters({"em_gpa": 40.0, "phi_b_deg": 25.0})
OTHER = complete_microparameters({"em_gpa": 55.0, "phi_b_deg": 20.0, "t_mpa": 6.0})


def sigma_d_only(test: LabTest) -> LabTest:
    return LabTest(test.confining_pressure_mpa, replace(test.curves, volumetric_strain=None))


def lab(pressure: float, with_volumetric_strain: bool = True) -> LabTest:
    test = LabTest(pressure, analytic_curves(TRUTH, pressure))
    return test if with_volumetric_strain else sigma_d_only(test)


def test_a_test_without_volumetric_strain_scores_its_sigma_d_curve_alone():
    simulated = analytic_curves(OTHER, 5.0)
    full = score_test(lab(5.0).curves, simulated, 5.0)
    alone = score_test(lab(5.0, False).curves, simulated, 5.0)
    by_hand = r2_curve(lab(5.0).curves.axial_strain, lab(5.0).curves.deviatoric_stress_mpa,
                       simulated.axial_strain, simulated.deviatoric_stress_mpa)
    assert alone.r2 == alone.r2_deviatoric_stress == pytest.approx(by_hand, rel=1e-12)
    assert by_hand > 0
    assert alone.r2_volumetric_strain is None and alone.curve_pairs == 1
    assert full.r2_deviatoric_stress == alone.r2_deviatoric_stress and full.r2_volumetric_strain > 0
    assert full.r2 == pytest.approx(0.5 * full.r2_deviatoric_stress + 0.5 * full.r2_volumetric_strain)


def test_every_curve_pair_weighs_the_same_whatever_else_its_test_measured():
    # A test with εv at σ3 = 1 MPa (two curve pairs), one without at 5 MPa (one pair), a Brazilian strength: four
    # terms of weight 0.5 each.
    simulated = {p: analytic_curves(OTHER, p) for p in (1.0, 5.0)}
    with_volume = score_test(lab(1.0).curves, simulated[1.0], 1.0)
    without = score_test(lab(5.0, False).curves, simulated[5.0], 5.0)
    brazilian = score_brazilian(BrazilianTest(3.0), [BrazilianTest(3.3)])
    expected = (0.5 * with_volume.r2_deviatoric_stress + 0.5 * with_volume.r2_volumetric_strain
                + 0.5 * without.r2_deviatoric_stress + 0.5 * brazilian.r2) / 2.0
    assert objective_value([with_volume, without, brazilian]) == pytest.approx(expected, rel=1e-12)
    # Tests of σd alone only: the plain mean of their R(σd–εa), whatever the weight of their type.
    other = score_test(lab(1.0, False).curves, simulated[1.0], 1.0)
    assert objective_value([other, without], LabTestWeights(triaxial=3.0)) == \
        pytest.approx(0.5 * (other.r2 + without.r2), rel=1e-12)


def test_the_pre_peak_variant_stops_at_its_share_of_the_peak_strain_without_an_onset_of_dilatancy():
    curves = lab(5.0).curves
    peak_strain = curves.axial_strain[int(np.argmax(curves.deviatoric_stress_mpa))]
    assert pre_peak_end(lab(5.0, False).curves, 0.8) == pytest.approx(0.8 * peak_strain)
    # With εv, the onset of dilatancy (its maximum) comes first here.
    assert pre_peak_end(curves, 0.8) < 0.8 * peak_strain
    score = score_test(lab(5.0, False).curves, analytic_curves(OTHER, 5.0), 5.0, ObjectiveSettings(0.8))
    assert score.r2 == pytest.approx(score.r2_deviatoric_stress + score.peak_stress_term)


def test_replicate_noise_is_measured_on_the_curve_pairs_the_test_is_scored_on():
    replicates = [analytic_curves(TRUTH, 5.0, replicate=r) for r in range(3)]
    stress_only = pairwise_r2(replicates, 5.0, volumetric_strain=False)
    both = pairwise_r2(replicates, 5.0)
    by_hand = np.mean([score_test(replace(a, volumetric_strain=None), b, 5.0).r2
                       for i, a in enumerate(replicates) for j, b in enumerate(replicates) if i != j])
    assert stress_only == pytest.approx(by_hand, rel=1e-12) and stress_only != pytest.approx(both)
    record = evaluate_microparameters([lab(5.0, False)], FakeSimulator(), TRUTH, {}, 0, replicates=3)
    assert record.replicate_noise == pytest.approx(
        pairwise_r2([o.triaxial for o in record.outcomes], 5.0, volumetric_strain=False), rel=1e-12)


def test_the_early_stopping_bound_of_a_test_without_volumetric_strain_bounds_its_score():
    experimental = lab(5.0, False).curves
    final = analytic_curves(OTHER, 5.0)
    score = score_test(experimental, final, 5.0).r2
    for points in (20, 40, len(final.axial_strain)):
        partial = replace(final, axial_strain=final.axial_strain[:points],
                          deviatoric_stress_mpa=final.deviatoric_stress_mpa[:points],
                          volumetric_strain=final.volumetric_strain[:points])
        assert 0.0 <= score_lower_bound(experimental, partial) <= score
    assert score_lower_bound(experimental, final) > 0.5 * score  # the whole σd term, not half of it
    record = evaluate_microparameters([lab(1.0), lab(5.0, False)], FakeSimulator(), OTHER, {}, 0)
    assert r2_lower_bound([lab(1.0), lab(5.0, False)], [], record.outcomes) == pytest.approx(record.r2, rel=1e-9)


def test_poissons_ratio_is_not_computable_without_volumetric_strain():
    properties = properties_of_test(5.0, lab(5.0, False).curves)
    assert properties.poissons_ratio is None and properties.youngs_modulus_gpa is not None
    assert "no volumetric strain" in properties.not_computable["poissons_ratio"]
    assert properties_of_test(5.0, lab(5.0).curves).poissons_ratio is not None


def test_the_surrogate_leaves_out_the_volumetric_strain_at_the_peak_where_no_specimen_gives_it():
    # σ3 = 1 MPa with εv; σ3 = 5 MPa has one specimen with, one without; σ3 = 10 MPa none with.
    tests = [lab(1.0), lab(5.0), lab(5.0, False), lab(10.0, False)]
    space = FeatureSpace.of(tests)
    volumetric = COMPRESSION_FEATURES.index("volumetric_strain_at_peak_percent")
    assert [volumetric in kept for kept in space.compression_columns] == [True, True, False]
    assert len(space.names) == 4 + 4 + 3
    assert not any(name.startswith("σ3 = 10 MPa") and "volumetric" in name for name in space.names)
    assert len(space.lab_values) == 4 + 4 + 3 + 3
    features, variance = space.simulated({p: [analytic_curves(OTHER, p)] for p in (1.0, 5.0, 10.0)})
    assert features.shape == (len(space.names),) and np.all(np.isfinite(features)) and variance is None
    # What the surrogate compares at σ3 = 10 MPa: the three features the lab gives, simulated and lab alike.
    at_10 = [k for k, name in enumerate(space.names) if name.startswith("σ3 = 10 MPa")]
    np.testing.assert_allclose([space.lab_values[space.lab_feature == k][0] for k in at_10],
                               compression_features(lab(10.0).curves)[:3])
    np.testing.assert_allclose(features[at_10], compression_features(analytic_curves(OTHER, 10.0))[:3])


def test_a_bayesian_calibration_runs_on_tests_of_sigma_d_alone():
    problem = CalibrationProblem([lab(1.0, False), lab(5.0, False)], {"em_gpa": (20.0, 100.0)})
    records = []
    result = calibrate(problem, FakeSimulator(), OptimizerSettings(method="bayesian", max_evaluations=12, seed=3),
                       records.append)
    assert len(records) == 12 and all(r.failure is None for r in records)
    assert all(s.r2_volumetric_strain is None for r in records for s in r.scores)
    records.sort(key=lambda r: r.index)  # told in index order, appended as each finished
    best = min(records, key=lambda r: r.r2)
    design, rounds = records[:4], records[4:]
    assert result.best_r2 == best.r2 < sorted(r.r2 for r in design)[1]
    # The rounds from the posterior come back to where the σd curves fit best, not only to the design's corners.
    assert min(abs(r.parameters["em_gpa"] - best.parameters["em_gpa"]) for r in rounds if r is not best) < 5.0
