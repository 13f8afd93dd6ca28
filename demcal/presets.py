"""Sample sizes and the loading protocol of the triaxial simulation."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

PACKING_SOLID_FRACTION = 0.57
"""What the Yade scripts' packing reaches in a walled box (the wall effect). yade_scripts/packing.py, which runs in
Yade's Python and cannot import demcal, holds the same constant; tests/demcal/test_presets.py keeps them equal."""


@dataclass(frozen=True)
class SampleGeometry:
    """A prism with a square base, loaded along its height (thesis: H = 2L)."""

    width_mm: float
    height_mm: float
    mean_radius_mm: float
    radius_fuzz: float = 1.0 / 3.0
    """Radii are uniform in mean_radius·(1 ± radius_fuzz)."""
    packing_seed: int = 1

    def estimated_spheres(self) -> int:
        """How many spheres the packing holds at the Yade script's solid fraction."""
        smallest, largest = self.mean_radius_mm * (1 - self.radius_fuzz), self.mean_radius_mm * (1 + self.radius_fuzz)
        # A fuzz too small to separate the two radii in floating point (schemathesis sent 1e-308) is no fuzz.
        mean_cube = (largest**4 - smallest**4) / (4 * (largest - smallest)) if largest > smallest else smallest**3
        return round(PACKING_SOLID_FRACTION * self.width_mm**2 * self.height_mm / (4.0 / 3.0 * math.pi * mean_cube))

    def to_dict(self) -> dict:
        return asdict(self)

    def scaled(self, factor: float) -> "SampleGeometry":
        """The same spheres in a prism `factor` times this one in every dimension (a cheaper fidelity)."""
        return replace(self, width_mm=self.width_mm * factor, height_mm=self.height_mm * factor)

    def brazilian_disc(self, protocol: "BrazilianProtocol") -> "SampleGeometry":
        """The Brazilian test's disc of this sample's spheres, as the box D × t × D it is cut from (its axis along
        the height): D the sample's width, or the protocol's smallest disc where that is wider."""
        diameter = max(self.width_mm, protocol.min_diameter_in_mean_diameters * 2 * self.mean_radius_mm)
        return replace(self, width_mm=diameter, height_mm=diameter * protocol.thickness_to_diameter)


SAMPLE_PRESETS: dict[str, SampleGeometry] = {
    # For tests: about 480 spheres, 5–20 s per triaxial test on one core.
    "tiny": SampleGeometry(width_mm=10.0, height_mm=20.0, mean_radius_mm=0.8),
    # About 1,600 spheres, about 2 minutes per test.
    "small": SampleGeometry(width_mm=15.0, height_mm=30.0, mean_radius_mm=0.8),
    # Half the thesis's sample in every dimension: about 5,200 spheres, an eighth of its spheres, half an hour per test.
    "medium": SampleGeometry(width_mm=22.156, height_mm=44.311, mean_radius_mm=0.8),
    # The thesis's sample: 44.3 × 88.6 mm, about 42,000 spheres here, hours per test.
    "paper": SampleGeometry(width_mm=44.311, height_mm=88.622, mean_radius_mm=0.8),
}


@dataclass(frozen=True)
class LoadingProtocol:
    """Thesis section 3.2: platen velocity and the post-peak stop rule."""

    platen_velocity_m_s: float = 0.125
    max_axial_strain: float = 0.007
    """The thesis's fixed limit; a calibration's follows its lab curves (`for_lab_strain`)."""
    record_every_iterations: int = 20
    max_iterations: int = 2_000_000
    density_kg_m3: float = 2700.0
    interaction_range: float = 1.5

    @classmethod
    def for_lab_strain(cls, longest_lab_axial_strain: float) -> "LoadingProtocol":
        """The strain limit a little beyond the lab's longest curve: R2 compares the common range only, so a
        simulation that stops short of the lab's end leaves part of the lab curve unscored, and one that runs past
        it simulates what nothing scores."""
        return cls(max_axial_strain=LAB_STRAIN_MARGIN * longest_lab_axial_strain)


LAB_STRAIN_MARGIN = 1.05
"""The simulation's strain limit over the lab's last axial strain."""
POST_PEAK_RATIO, POST_PEAK_RATIO_LOW_CONFINEMENT, LOW_CONFINEMENT_MPA = 0.9, 0.5, 0.5
"""yade_scripts/triaxial.py's stop rule: σd below this fraction of its peak (the second at σ3 ≤ 0.5 MPa)."""


@dataclass(frozen=True)
class BrazilianProtocol:
    """The Brazilian (indirect tensile) test: a disc loaded across a diameter between two flat platens."""

    thickness_to_diameter: float = 0.5
    """ISRM's suggested method: t/D ≈ 0.5."""
    min_diameter_in_mean_diameters: float = 15.0 / 1.6
    """The 15 mm disc of 0.8 mm spheres (about 290 of them, 3 s): measured to split along the loaded diameter.
    The tiny sample's 10 mm disc (6 spheres across, 75 in all) crushes under a platen and tilts instead, at
    σt 2.0 MPa on one packing against 5.1–5.3 on two others."""
    platen_velocity_m_s: float = 0.125
    """As the triaxial test's. Measured on the 15 mm disc (three packings, t = 4.5 MPa): halving it moves σt by
    −7, +6 and −4 %, within the packings' own ±6 % scatter; 0.25 m/s gives 8 % more."""
    max_diametral_strain: float = 0.01
    """Platen closing over D at which the test stops if the disc has not split (it peaks at 0.0015–0.003)."""
    record_every_iterations: int = 10
    max_iterations: int = 2_000_000
