"""Sample sizes and the loading protocol of the triaxial simulation."""

from __future__ import annotations

from dataclasses import asdict, dataclass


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
        """About how many spheres a dense random packing (porosity ~0.37) holds."""
        mean_volume = 4.0 / 3.0 * 3.141592653589793 * self.mean_radius_mm**3 * (1.0 + self.radius_fuzz**2)
        return int(0.63 * self.width_mm**2 * self.height_mm / mean_volume)

    def to_dict(self) -> dict:
        return asdict(self)


SAMPLE_PRESETS: dict[str, SampleGeometry] = {
    # For tests: about 300 spheres, ≤ 30 s per triaxial test on one core.
    "tiny": SampleGeometry(width_mm=10.0, height_mm=20.0, mean_radius_mm=0.8),
    # About 1,500 spheres, ~5 minutes per test.
    "small": SampleGeometry(width_mm=15.0, height_mm=30.0, mean_radius_mm=0.8),
    # The thesis's sample: 44.3 × 88.6 mm, ~38,000 spheres, hours per test.
    "paper": SampleGeometry(width_mm=44.311, height_mm=88.622, mean_radius_mm=0.8),
}


@dataclass(frozen=True)
class LoadingProtocol:
    """Thesis section 3.2: platen velocity and the post-peak stop rule."""

    platen_velocity_m_s: float = 0.125
    max_axial_strain: float = 0.007
    record_every_iterations: int = 20
    max_iterations: int = 2_000_000
    density_kg_m3: float = 2700.0
    interaction_range: float = 1.5
