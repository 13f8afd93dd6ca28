"""What the API says about an uploaded lab file: what was read, every conversion made and every warning
(LabFileReport), and for a preview the curves read (LabFilePreview)."""

from __future__ import annotations

from pydantic import BaseModel


class LabFileReport(BaseModel):
    """What was read from one uploaded lab file, and every conversion made on the way."""

    file: str
    conversions: list[str]
    metadata: dict[str, str | float]
    warnings: list[str] = []
    """What was dropped from the data (the points of a post-peak snap-back, an artefact at the curve's start), or
    looks garbled, with its data rows."""


class LabFilePreview(LabFileReport):
    tests: list[dict]
    """The curves read, per test; confining_pressure_mpa is null when neither the file nor its metadata gives it."""
