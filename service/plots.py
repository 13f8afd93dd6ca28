"""Figures for reports: the R2 history (thesis Fig. 4.1) and the curve comparisons (Figs. 4.2–4.3)."""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

MEDIA_TYPES = {"png": "image/png", "svg": "image/svg+xml"}


def _render(figure, image_format: str) -> bytes:
    buffer = io.BytesIO()
    figure.tight_layout()
    figure.savefig(buffer, format=image_format, dpi=110)
    plt.close(figure)
    return buffer.getvalue()


def r2_history(evaluations: list[tuple[int, float | None]], title: str, image_format: str) -> bytes:
    """Each evaluation's R2 and the best so far against the evaluation number, log scale."""
    figure, axis = plt.subplots(figsize=(7, 4))
    scored = [(i + 1, r2) for i, r2 in evaluations if r2 is not None and r2 > 0]
    if scored:
        numbers, values = zip(*scored)
        axis.plot(numbers, values, ".", color="0.6", label="evaluation")
        axis.step(numbers, np.minimum.accumulate(values), where="post", color="C0", label="best so far")
        axis.set_yscale("log")
        axis.legend()
    axis.set(xlabel="evaluation number", ylabel="R2 (dimensionless)", title=title)
    axis.grid(alpha=0.3, which="both")
    return _render(figure, image_format)


def curve_comparison(tests: list[dict], title: str, image_format: str) -> bytes:
    """Measured against best simulated σd–εa and εv–εa, one colour per σ3."""
    figure, (stress_axis, volume_axis) = plt.subplots(1, 2, figsize=(11, 4.2))
    for colour, test in enumerate(tests):
        label = f"σ3 = {test['confining_pressure_mpa']:g} MPa"
        for curves, style, kind in ((test["experimental"], "-", "lab"), (test["simulated"], "--", "DEM")):
            if curves is None:
                continue
            strain = 100 * np.asarray(curves["axial_strain"])
            stress_axis.plot(strain, curves["deviatoric_stress_mpa"], style, color=f"C{colour}", label=f"{label}, {kind}")
            volume_axis.plot(strain, 100 * np.asarray(curves["volumetric_strain"]), style, color=f"C{colour}",
                             label=f"{label}, {kind}")
    stress_axis.set(xlabel="axial strain εa (%)", ylabel="deviatoric stress σ1 − σ3 (MPa)")
    volume_axis.set(xlabel="axial strain εa (%)", ylabel="volumetric strain εv (%, compaction +)")
    for axis in (stress_axis, volume_axis):
        axis.grid(alpha=0.3)
        axis.legend(fontsize=7)
    figure.suptitle(title)
    return _render(figure, image_format)
