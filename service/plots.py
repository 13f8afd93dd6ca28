"""Figures for reports: the R2 history (thesis Fig. 4.1), the curve comparisons (Figs. 4.2–4.3) with the
replicates' spread, and the evaluated points pair by pair with the set that cannot be told from the best."""

from __future__ import annotations

import io
from typing import Sequence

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
        numbers, values = zip(*scored, strict=True)
        axis.plot(numbers, values, ".", color="0.6", label="evaluation")
        axis.step(numbers, np.minimum.accumulate(values), where="post", color="C0", label="best so far")
        axis.set_yscale("log")
        axis.legend()
    axis.set(xlabel="evaluation number", ylabel="R2 (dimensionless)", title=title)
    axis.grid(alpha=0.3, which="both")
    return _render(figure, image_format)


def curve_comparison(tests: list[dict], title: str, image_format: str, brazilian_tests: Sequence[dict] = (),
                     value_tests: Sequence[dict] = ()) -> bytes:
    """Measured against best simulated σd–εa and εv–εa (the lab's where it has εv), one colour per σ3; with
    Brazilian tests, a panel of the discs' load curves; with value tests, a panel of the peak strengths against
    σ3, the moduli in its legend."""
    panels = 2 + bool(brazilian_tests) + bool(value_tests)
    figure, axes = plt.subplots(1, panels, figsize=(5.5 * panels, 4.2))
    stress_axis, volume_axis = axes[:2]
    for colour, test in enumerate(tests):
        label = "UCS" if test["confining_pressure_mpa"] == 0 else f"σ3 = {test['confining_pressure_mpa']:g} MPa"
        for curves, style, kind in ((test["experimental"], "-", "lab"), (test["simulated"], "--", "DEM")):
            if curves is None:
                continue
            strain = 100 * np.asarray(curves["axial_strain"])
            stress_axis.plot(strain, curves["deviatoric_stress_mpa"], style, color=f"C{colour}",
                             label=f"{label}, {kind}")
            if curves.get("volumetric_strain") is not None:  # a lab test of σd–εa alone has none
                volume_axis.plot(strain, 100 * np.asarray(curves["volumetric_strain"]), style, color=f"C{colour}",
                                 label=f"{label}, {kind}")
        if test.get("replicates"):
            strain, stress_band, volume_band = replicate_band(test["simulated"]["axial_strain"], test["replicates"])
            stress_axis.fill_between(100 * strain, *stress_band, color=f"C{colour}", alpha=0.2, linewidth=0,
                                     label=f"{label}, {len(test['replicates'])} DEM packings (range)")
            volume_axis.fill_between(100 * strain, *(100 * volume_band), color=f"C{colour}", alpha=0.2, linewidth=0)
    stress_axis.set(xlabel="axial strain εa (%)", ylabel="deviatoric stress σ1 − σ3 (MPa)")
    volume_axis.set(xlabel="axial strain εa (%)", ylabel="volumetric strain εv (%, compaction +)")
    if brazilian_tests:
        brazilian_panel(axes[2], brazilian_tests)
    if value_tests:
        value_panel(axes[-1], tests, value_tests)
    for axis in axes:
        axis.grid(alpha=0.3)
        if axis.get_legend_handles_labels()[0]:
            axis.legend(fontsize=7)
    figure.suptitle(title)
    return _render(figure, image_format)


def brazilian_panel(axis, brazilian_tests: Sequence[dict]) -> None:
    """The simulated discs' load curves (one disc per replicate, shared by every Brazilian specimen) and the lab's
    where given, with the strengths in the legend."""
    simulated = brazilian_tests[0]
    for replicate, curve in enumerate(simulated["replicates"]):
        axis.plot(curve["platen_displacement_mm"], curve["force_kn"], "--", color="0.3", alpha=0.8,
                  label=None if replicate else
                  f"DEM disc (σt = {simulated['simulated_tensile_strength_mpa']:.3g} MPa)")
    for colour, test in enumerate(brazilian_tests):
        if test["experimental"] is not None:
            axis.plot(test["experimental"]["platen_displacement_mm"], test["experimental"]["force_kn"], "-",
                      color=f"C{colour}", label=f"lab {colour + 1} (σt = {test['lab_tensile_strength_mpa']:.3g} MPa)")
        else:
            axis.plot([], [], " ", label=f"lab {colour + 1}: σt = {test['lab_tensile_strength_mpa']:.3g} MPa")
    axis.set(xlabel="platen displacement (mm)", ylabel="load (kN)", title="Brazilian test")


def value_panel(axis, tests: Sequence[dict], value_tests: Sequence[dict]) -> None:
    """Peak σ1 against σ3: the lab's strengths and the curve tests' peaks, beside the model's at each σ3; each
    moduli test's E (and ν), lab and model, in the legend."""
    strengths = [t for t in value_tests if t["test_type"] == "strength"]
    lab = [(t["confining_pressure_mpa"], t["confining_pressure_mpa"] + t["lab_values"]["peak_deviatoric_stress_mpa"])
           for t in strengths]
    lab_curves = [(t["confining_pressure_mpa"], t["confining_pressure_mpa"] + max(t["experimental"]
                   ["deviatoric_stress_mpa"])) for t in tests]
    model = {t["confining_pressure_mpa"]: t["confining_pressure_mpa"] + t["simulated_values"]
             ["peak_deviatoric_stress_mpa"] for t in strengths if t["simulated_values"]}
    model.update({t["confining_pressure_mpa"]: t["confining_pressure_mpa"] + max(t["simulated"]
                  ["deviatoric_stress_mpa"]) for t in tests})
    for points, marker, label in ((lab, "o", "lab peak strengths"), (lab_curves, "s", "lab curves' peaks")):
        if points:
            axis.plot(*zip(*points, strict=True), marker, color="C0", fillstyle="none", label=label)
    if model:
        sigma3 = sorted(model)
        axis.plot(sigma3, [model[p] for p in sigma3], "x--", color="C3", label="DEM")
    for t in value_tests:
        if t["test_type"] == "moduli":
            simulated = t["simulated_values"] or {}
            text = ", ".join(f"{name.split('_')[0]} lab {value:.3g} / DEM {simulated.get(name, float('nan')):.3g}"
                             for name, value in t["lab_values"].items())
            axis.plot([], [], " ", label=f"σ3 = {t['confining_pressure_mpa']:g} MPa: {text}")
    axis.set(xlabel="confining pressure σ3 (MPa)", ylabel="peak axial stress σ1 (MPa)", title="strengths and moduli")


def replicate_band(axial_strain: list[float], replicates: list[dict]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(strain, [min, max] of σd, [min, max] of εv) over the replicates, on the mean curve's strains."""
    strain = np.asarray(axial_strain)
    stress = [np.interp(strain, r["axial_strain"], r["deviatoric_stress_mpa"]) for r in replicates]
    volume = [np.interp(strain, r["axial_strain"], r["volumetric_strain"]) for r in replicates]
    return (strain, np.array([np.min(stress, axis=0), np.max(stress, axis=0)]),
            np.array([np.min(volume, axis=0), np.max(volume, axis=0)]))


def parameter_pairs(points: list[tuple[dict[str, float], float]], names: list[str], units: dict[str, str],
                    indistinguishable: list[int], best: int | None, title: str, image_format: str) -> bytes:
    """Every pair of free parameters: evaluated points coloured by log R2, the indistinguishable set ringed."""
    pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1:]] or [(names[0], names[0])]
    columns = min(len(pairs), 3)
    rows = -(-len(pairs) // columns)
    figure, axes = plt.subplots(rows, columns, figsize=(4.2 * columns, 3.8 * rows), squeeze=False)
    values = np.array([max(r2, 1e-12) for _, r2 in points]) if points else np.array([1.0])
    for axis, (x_name, y_name) in zip(axes.flat, pairs, strict=False):
        if points:
            x = [p[x_name] for p, _ in points]
            y = [p[y_name] for p, _ in points]
            scatter = axis.scatter(x, y, c=np.log10(values), cmap="viridis_r", s=18)
            ringed = [i for i in indistinguishable if i < len(points)]
            axis.scatter([x[i] for i in ringed], [y[i] for i in ringed], facecolors="none", edgecolors="red",
                         s=60, linewidths=1.2, label="indistinguishable from the best")
            if best is not None and best < len(points):
                axis.scatter([x[best]], [y[best]], marker="*", color="red", s=140, label="best")
        axis.set(xlabel=f"{x_name} ({units[x_name]})", ylabel=f"{y_name} ({units[y_name]})")
        axis.grid(alpha=0.3)
    for axis in list(axes.flat)[len(pairs):]:
        axis.axis("off")
    if points:
        figure.colorbar(scatter, ax=axes.ravel().tolist(), label="log10 R2")
        axes.flat[0].legend(fontsize=7)
    figure.suptitle(title)
    buffer = io.BytesIO()
    figure.savefig(buffer, format=image_format, dpi=110)
    plt.close(figure)
    return buffer.getvalue()
