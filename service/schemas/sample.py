"""The simulated sample of a request (SampleIn): a named preset or an explicit prism, on one or more packings, within
the sphere counts supported; its geometry, and its form as stored for the worker and back (`resolved`,
`from_resolved`)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from demcal.presets import SAMPLE_PRESETS, SampleGeometry
from demcal.service.schemas.base import StrictModel
from demcal.storage.stored_requests import StoredSample

MAX_SPHERES = 200_000
MIN_SPHERES = 50
MIN_MEAN_RADIUS_MM = 1e-3
MAX_REPLICATES = 16


def too_narrow(geometry: SampleGeometry) -> bool:
    """Narrower than 4 largest sphere radii: too few spheres across for a prism (the calibration's, or a cheap one)."""
    return geometry.width_mm < 4 * geometry.mean_radius_mm * (1 + geometry.radius_fuzz)


class SampleIn(StrictModel):
    """A named preset, or an explicit prism (all three sizes, in mm)."""

    preset: Literal["tiny", "small", "medium", "paper"] | None = Field(
        None, description="tiny ≈ 480 spheres (tests), small ≈ 1,600, medium ≈ 5,200 (half the paper prism in "
        "each dimension), paper = the thesis's 44.3 × 88.6 mm (about 42,000)"
    )
    width_mm: float | None = Field(None, gt=0, le=1000)
    height_mm: float | None = Field(None, gt=0, le=2000)
    # A floor: below it the estimated sphere count under- or overflows a float (schemathesis sent 1e-300).
    mean_radius_mm: float | None = Field(None, ge=MIN_MEAN_RADIUS_MM, le=100)
    radius_fuzz: float = Field(1.0 / 3.0, ge=0.0, lt=1.0, description="radii uniform in mean·(1 ± fuzz)")
    packing_seed: int = Field(1, ge=0, le=2**31 - 1)
    replicates: int = Field(
        1, ge=1, le=MAX_REPLICATES, description="M: every lab test is simulated on M packings (packing_seed, "
        "packing_seed + 1, …) and scored against their mean curve; M ≥ 2 measures each evaluation's noise and "
        "gives the calibration its intervals",
    )

    @model_validator(mode="after")
    def _one_way(self) -> "SampleIn":
        sizes = (self.width_mm, self.height_mm, self.mean_radius_mm)
        if self.preset is not None and any(v is not None for v in sizes):
            raise ValueError("give either preset or width_mm, height_mm and mean_radius_mm, not both")
        if self.preset is None:
            if self.width_mm is None or self.height_mm is None or self.mean_radius_mm is None:
                raise ValueError("without a preset, width_mm, height_mm and mean_radius_mm are all required")
            geometry = self.geometry()
            if too_narrow(geometry):
                raise ValueError("width_mm must be at least 4 largest sphere radii")
            if not MIN_SPHERES <= geometry.estimated_spheres() <= MAX_SPHERES:
                raise ValueError(
                    f"the sample would hold about {geometry.estimated_spheres()} spheres; "
                    f"between {MIN_SPHERES} and {MAX_SPHERES} are supported"
                )
        return self

    def resolved(self) -> dict:
        """The preset's name (or None), the sizes it stands for and the replicates, as the worker reads them."""
        return {"preset": self.preset, **self.geometry().to_dict(), "replicates": self.replicates}

    @classmethod
    def from_resolved(cls, stored: StoredSample) -> "SampleIn":
        """Back from `resolved()`: the same preset, or the same explicit prism, on as many packings."""
        if stored.preset is not None:
            return cls(preset=stored.preset, packing_seed=stored.packing_seed, replicates=stored.replicates)
        return cls(**stored.model_dump(exclude={"preset"}))

    def geometry(self) -> SampleGeometry:
        if self.preset is not None:
            preset = SAMPLE_PRESETS[self.preset]
            return SampleGeometry(preset.width_mm, preset.height_mm, preset.mean_radius_mm, preset.radius_fuzz,
                                  self.packing_seed)
        if self.width_mm is None or self.height_mm is None or self.mean_radius_mm is None:
            raise ValueError("without a preset, width_mm, height_mm and mean_radius_mm are all required")
        return SampleGeometry(self.width_mm, self.height_mm, self.mean_radius_mm, self.radius_fuzz, self.packing_seed)
