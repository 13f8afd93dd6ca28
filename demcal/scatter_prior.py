"""The scatter between packings of a sample preset, measured once on many packings: the prior of a calibration's noise.

Contract: `scatter_prior_for(sample)` returns the `ScatterPrior` measured at the sample's geometry (whatever its
packing seed; today tiny and small); for a prism of the same spheres and proportions that was not measured (medium,
paper, a lab's own size), the measure of the nearest size scaled to its sphere count (`ScatterPrior.scaled_to`,
`extrapolated_from` says from which), with few degrees of freedom; else None. `ScatterPrior.variance(name, level)`
gives one specimen's variance between packings of the feature called `name` (demcal.surrogate's names, "σ3 = 1 MPa:
peak_deviatoric_stress_mpa"), for a lab value `level`, with its degrees of freedom, or None for a feature it did not
measure; a compression feature at a σ3 between the measured ones is interpolated linearly in σ3, and held at the
nearest one beyond them. `ScatterPrior.correlation` gives the measured correlation of a specimen's deviations
between the features it measured at exactly their σ3.

Why: a calibration measures the scatter at its few scatter points (2 points × 3 packings: 4 degrees of freedom per
feature), and a variance from 4 degrees of freedom is below half the true one about one time in five; a feature
whose scatter is underestimated reads the lab specimen's own deviation as evidence. The preset's measure has 42
(8 packings × 6 truths), and `demcal.surrogate.FeatureSpace.packing_scatter` pools the two by their degrees of
freedom. Measured by bench/packing_scatter.py; docs/bayesian.md, "The noise of a feature".

Notes
-----
Why 1/√N: a packing's deviation of a strength or a modulus is an average over its grains' local arrangements, so
its variance falls as the number of spheres N; the Brazilian disc's with the disc's own spheres. Measured on the
one pair there is, small (1,615 spheres, 14 degrees of freedom) over tiny (478, 42): the 12 compression features'
sds shrink by a geometric mean of 0.49 where √(478/1615) = 0.54, and the disc, the same 15 mm disc at both, by 0.97.
The features' log-ratios scatter by 0.32 about their mean, of which the two measures' own noise explains 0.22: an
extrapolated sd is worth about as much as a variance from 1 / (2 · 0.32²) ≈ 5 degrees of freedom
(`EXTRAPOLATED_DEGREES_OF_FREEDOM`), so a calibration's own scatter points weigh in beside it. The correlation
between features is the nearest measure's, unscaled.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from demcal.presets import BrazilianProtocol, SampleGeometry

MEASURED = Path(__file__).with_name("data")
"""Where bench/packing_scatter.py writes each preset's measure: packing_scatter_<preset>.json."""
_COMPRESSION_NAME = re.compile(r"^σ3 = (?P<pressure>[-+0-9.e]+) MPa: (?P<kind>\w+)$")
EXTRAPOLATED_DEGREES_OF_FREEDOM = 5
"""What an sd scaled from another size is worth (Notes)."""


@dataclass(frozen=True)
class ScatterPrior:
    geometry: dict
    """The sample it was measured on (`SampleGeometry.to_dict()` without its packing seed)."""
    scatter: dict[str, dict]
    """Feature name → {"sd": one specimen's sd between packings, a share of the feature's value where "relative"
    (else in its own unit), "relative", "degrees_of_freedom"}."""
    correlation_names: tuple[str, ...]
    correlation_matrix: np.ndarray
    extrapolated_from: dict | None = None
    """None where measured at `geometry`; else the geometry of the measure it was scaled from (`scaled_to`)."""

    @classmethod
    def read(cls, path: Path) -> "ScatterPrior":
        document = json.loads(path.read_text())
        return cls(document["geometry"], document["scatter"], tuple(document["correlation"]["names"]),
                   np.array(document["correlation"]["matrix"], dtype=float))

    def scaled_to(self, sample: SampleGeometry) -> "ScatterPrior":
        """This measure at another size of the same spheres: every sd times √(N measured / N), N the prism's spheres
        for a compression feature and the disc's own for the others (the Brazilian disc's), its degrees of freedom
        at most `EXTRAPOLATED_DEGREES_OF_FREEDOM`."""
        measured = SampleGeometry(**self.geometry)
        prism = math.sqrt(measured.estimated_spheres() / sample.estimated_spheres())
        protocol = BrazilianProtocol()
        disc = math.sqrt(measured.brazilian_disc(protocol).estimated_spheres()
                         / sample.brazilian_disc(protocol).estimated_spheres())
        scatter = {name: {**row, "sd": row["sd"] * (prism if _COMPRESSION_NAME.match(name) else disc),
                          "degrees_of_freedom": min(row["degrees_of_freedom"], EXTRAPOLATED_DEGREES_OF_FREEDOM)}
                   for name, row in self.scatter.items()}
        return ScatterPrior(_geometry_key(sample), scatter, self.correlation_names, self.correlation_matrix,
                            extrapolated_from=self.geometry)

    def _row(self, name: str) -> dict | None:
        if name in self.scatter:
            return self.scatter[name]
        match = _COMPRESSION_NAME.match(name)
        if match is None:
            return None
        pressure, kind = float(match["pressure"]), match["kind"]
        measured = sorted((float(m["pressure"]), row) for other, row in self.scatter.items()
                          if (m := _COMPRESSION_NAME.match(other)) is not None and m["kind"] == kind)
        if not measured:
            return None
        pressures = [p for p, _ in measured]
        sds = [row["sd"] for _, row in measured]
        return {"sd": float(np.interp(pressure, pressures, sds)), "relative": measured[0][1]["relative"],
                "degrees_of_freedom": min(row["degrees_of_freedom"] for _, row in measured)}

    def variance(self, name: str, level: float) -> tuple[float, int] | None:
        """(one specimen's variance of feature `name` about a lab value `level`, its degrees of freedom), or None."""
        row = self._row(name)
        if row is None or (row["relative"] and not math.isfinite(level)):
            return None
        sd = row["sd"] * abs(level) if row["relative"] else row["sd"]
        return sd**2, int(row["degrees_of_freedom"])

    def correlation(self, names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
        """(the indices into `names` of the features measured at exactly their name, their correlation matrix)."""
        known = [(i, self.correlation_names.index(n)) for i, n in enumerate(names) if n in self.correlation_names]
        if not known:
            return np.empty(0, dtype=int), np.empty((0, 0))
        mine, theirs = (np.array(k, dtype=int) for k in zip(*known, strict=True))
        return mine, self.correlation_matrix[np.ix_(theirs, theirs)]


def _geometry_key(sample: SampleGeometry) -> dict:
    geometry = asdict(sample)
    geometry.pop("packing_seed")
    return geometry


@lru_cache(maxsize=None)
def _measured() -> tuple[ScatterPrior, ...]:
    return tuple(ScatterPrior.read(path) for path in sorted(MEASURED.glob("packing_scatter_*.json")))


def scatter_prior_for(sample: SampleGeometry) -> ScatterPrior | None:
    """The measured prior of the sample's geometry; else the nearest measured size's of the same spheres and
    proportions (height over width within 1 %), scaled to the sample (`ScatterPrior.scaled_to`); else None."""
    key = _geometry_key(sample)
    exact = next((prior for prior in _measured() if prior.geometry == key), None)
    if exact is not None:
        return exact
    alike = [prior for prior in _measured()
             if (g := prior.geometry)["mean_radius_mm"] == key["mean_radius_mm"]
             and g["radius_fuzz"] == key["radius_fuzz"]
             and abs(g["height_mm"] / g["width_mm"] / (key["height_mm"] / key["width_mm"]) - 1) <= 0.01]
    if not alike:
        return None
    spheres = sample.estimated_spheres()
    nearest = min(alike, key=lambda p: abs(math.log(SampleGeometry(**p.geometry).estimated_spheres() / spheres)))
    return nearest.scaled_to(sample)
