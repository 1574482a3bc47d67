"""The paper's figures and the numbers they assert: ``python -m apam_gym.reports.bench paper``.

The data behind the figures are ``apam_gym.reports.paper``'s (pure functions of the
model); this module draws them with matplotlib (imported inside the plotting functions
only) and writes one PNG per figure (``write_figures``), and tabulates the numbers the
figures assert against the paper's (``summary_table``). ``main`` does both.
"""

from __future__ import annotations

import io
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from apam_gym.model.actuator import VACUUM_PA, Apam
from apam_gym.model.bending import BendingCell, planar_chambers, settled_device
from apam_gym.model.pneumatics import MATERIALS, ChamberLimits
from apam_gym.reports.paper import (
    _MATERIAL_LABELS,
    HELD_LENGTH,
    HELD_STIFFNESS,
    PAPER_CELLS,
    PAPER_CONTACT_LENGTH,
    PAPER_CRITICAL_LENGTH,
    PAPER_LONGEST,
    PAPER_MATERIALS,
    PAPER_SHORTEST,
    PAPER_STRAIN,
    ArcVolumeError,
    Demonstrations,
    LoadCurve,
    MembraneProfile,
    PressureContour,
    ReachableRegion,
    RestLengthGrid,
    StrainRange,
    VolumeCurves,
    _min_cell_length,
    arc_volume_error,
    constant_length_contour,
    demonstrations,
    fig10_pressures,
    fit_line,
    load_curves,
    membrane_profiles,
    paper_apam,
    pressure_contours,
    reachable_region,
    rest_length_grid,
    strain_range,
    volume_curves,
)

__all__ = ["FIG3_CELL_LENGTHS", "FIG6_CONTOUR_LENGTHS", "FIG14_CASES", "main", "plot_fig3", "plot_fig5", "plot_fig6",
           "plot_fig7", "plot_fig10", "plot_fig11", "plot_fig12", "plot_fig14", "plot_fig14_frames", "summary_table",
           "write_figures"]

_CM, _KPA, _N_PER_CM = 1e2, 1e-3, 1e-2
_MATERIAL_COLOURS = ("tab:orange", "tab:green")

# -- the report --------------------------------------------------------------------------------
FIG3_CELL_LENGTHS = (0.020, 0.0243, 0.028, 0.032, 0.036)
"""Cell lengths (m) of Fig. 3: contact regime, the contact boundary, free arcs."""
FIG6_CONTOUR_LENGTHS = (0.010, 0.020, 0.0243, 0.030, 0.035)
"""Lengths (m) whose constant-length contours are fitted with lines in the table."""
FIG14_CELLS = 6
FIG14_CASES = ((5e3, 15e3), (-5e3, 15e3))
"""Fig. 14's two configurations: (inner pressure, the one pressurised outer chamber's) in
Pa, the other two outer chambers vented; the paper gives no pressures, these are the
bending device's checks (tests/model/test_bending.py)."""


def _fmt_intervals(intervals: Sequence[tuple[float, float]], taut: float) -> str:
    if not intervals:
        return "none"
    parts = []
    for low, high in intervals:
        end = f"{high * _CM:.2f} (taut)" if high >= taut else f"{high * _CM:.3f}"
        parts.append(f"{low * _CM:.3f} to {end}")
    return ", ".join(parts) + " cm"


def summary_table(*, min_cell_length: float | None = None) -> str:
    """The numbers the figures assert, as Markdown (paper geometry and materials)."""
    cell = paper_apam()
    actuator = paper_apam(PAPER_CELLS)
    stack = _min_cell_length(cell, min_cell_length)
    rows = [
        ("Fig. 5: contact boundary 2 L0/pi", f"{cell.contact_length * _CM:.3f} cm",
         f"{PAPER_CONTACT_LENGTH * _CM:.2f} cm"),
        ("Fig. 5: L_crit (maximum outer volume)", f"{cell.critical_length * _CM:.3f} cm",
         f"{PAPER_CRITICAL_LENGTH * _CM:.2f} cm"),
    ]
    lengths = np.repeat(FIG6_CONTOUR_LENGTHS, 25).reshape(-1, 25)
    p_in = np.where(lengths < cell.critical_length, -1.0, 1.0) * np.linspace(1e3, 50e3, 25)
    p_out = constant_length_contour(cell, lengths, p_in)
    fits = []
    for row in range(len(FIG6_CONTOUR_LENGTHS)):
        fit = fit_line(p_in[row], p_out[row])
        fits.append(fit.max_residual / fit.scale)
    rows.append(("Fig. 6b: constant-length contours at "
                 f"{', '.join(f'{L * _CM:g}' for L in FIG6_CONTOUR_LENGTHS)} cm, largest "
                 "deviation from a fitted line", f"{max(fits):.1e} of p_out", "straight lines"))
    demos = [demonstrations(cell, material, min_cell_length=stack) for material in PAPER_MATERIALS]
    for demo in demos:
        rows.append((f"Fig. 11, {demo.label}: lengths where "
                     f"{HELD_STIFFNESS * _N_PER_CM:g} N/cm is held",
                     _fmt_intervals(demo.length_intervals, cell.max_length),
                     "roughly 20 N/cm held while the length increases"))
    for demo in demos:
        k_min, k_max = demo.stiffness_interval
        p_in, p_out = demo.stiff_pressures
        rows.append((f"Fig. 11, {demo.label}: stiffness at "
                     f"{HELD_LENGTH * _CM:g} cm", f"{k_min * _N_PER_CM:g} to "
                     f"{k_max * _N_PER_CM:.1f} N/cm (top: p_in {p_in * _KPA:.1f}, p_out "
                     f"{p_out * _KPA:.1f} kPa)", "roughly 3.3 cm held while the stiffness increases"))
    nylon = MATERIALS["reinforced_nylon"]
    model = strain_range(actuator, nylon, min_cell_length=stack)
    paper_stack = strain_range(actuator, nylon, min_cell_length=PAPER_SHORTEST / PAPER_CELLS)
    needed = actuator.max_length / (1 + PAPER_STRAIN)
    paper_strain = (PAPER_LONGEST - PAPER_SHORTEST) / PAPER_SHORTEST
    rows += [
        (f"Fig. 12: strain, {PAPER_CELLS} cells, disk stack {stack * 1e3:g} mm per cell "
         "(the scenes' default)", f"{model.min_length * 1e3:.1f} to {model.max_length * 1e3:.1f}"
         f" mm: {model.strain:.0%}", f"{PAPER_SHORTEST * 1e3:g} to {PAPER_LONGEST * 1e3:g} mm: "
         f"{paper_strain:.0%} (ratio {PAPER_LONGEST / PAPER_SHORTEST:.1f}), stated ~1400 %"),
        (f"Fig. 12: strain with the paper's collapsed length ({PAPER_SHORTEST * 1e3:g} mm)",
         f"{paper_stack.min_length * 1e3:.1f} to {paper_stack.max_length * 1e3:.1f} mm: "
         f"{paper_stack.strain:.0%}", f"longest measured {PAPER_LONGEST * 1e3:g} mm = "
         f"{PAPER_LONGEST / actuator.max_length:.0%} of cells * L0"),
        ("Fig. 12: collapsed length that gives 1400 % with the model's longest",
         f"{needed * 1e3:.2f} mm ({needed / PAPER_CELLS * 1e3:.2f} mm per cell)",
         f"{PAPER_SHORTEST * 1e3:g} mm measured"),
    ]
    lines = ["| figure: quantity | model | paper |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    return "\n".join(lines)


# -- plotting (matplotlib imported here only) ---------------------------------------------------
_DPI = 90


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"font.size": 9, "axes.titlesize": 9.5, "legend.fontsize": 7.5,
                         "axes.grid": True, "grid.alpha": 0.3})
    return plt


def _save(figure, path: Path) -> Path:
    """Write the figure as a 256-colour PNG (a third of the size; the plots have few colours)."""
    import matplotlib.pyplot as plt
    from PIL import Image  # a dependency of matplotlib

    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, dpi=_DPI, format="png")
    plt.close(figure)
    buffer.seek(0)
    with Image.open(buffer) as image:
        image.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(
            path, optimize=True)
    return path


def plot_fig3(profiles: Sequence[MembraneProfile], errors: ArcVolumeError, apam: Apam,
              path: Path) -> Path:
    """Fig. 3: cells side by side, BVP (solid) against the arc (dashed); the volume error."""
    plt = _pyplot()
    figure, (left, right) = plt.subplots(1, 2, figsize=(9.0, 3.5),
                                         gridspec_kw={"width_ratios": [1.6, 1]})
    R = apam.radius
    offset = 0.0
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for profile, colour in zip(profiles, colours, strict=False):
        l = profile.cell_length
        centre = offset + l / 2
        for xs, ys, style, label in ((profile.bvp_x, profile.bvp_y, "-", "BVP (eq. 6)"),
                                     (profile.arc_x, profile.arc_y, "--", "circular arc")):
            x = np.concatenate([-xs[::-1], xs]) + centre
            y = np.concatenate([ys[::-1], ys])
            left.plot(x * _CM, y * _CM, style, color=colour if style == "-" else "k",
                      lw=1.4 if style == "-" else 0.9, label=label if offset == 0 else None)
        for edge in (offset, offset + l):
            left.plot([edge * _CM] * 2, [0, R * _CM], color="0.6", lw=2.5, solid_capstyle="butt")
        left.text(centre * _CM, 0.25, f"l = {l * _CM:.2f}", ha="center", fontsize=7.5,
                  color=colour)
        right.plot(l * _CM, 100 * profile.volume_difference, "o", color=colour, ms=5)
        offset += l + 0.006
    left.axhline(R * _CM, color="0.3", lw=0.8)
    left.set_xlim(-0.3, offset * _CM)
    left.set_ylim(0, R * _CM * 1.32)
    left.set_xlabel("axial position (cm), cells side by side (cell length l in cm)")
    left.set_ylabel("distance from the axis (cm)")
    left.set_title(f"(a) inner membrane, R = {R * _CM:g} cm, L0 = {apam.membrane_length * _CM:g}"
                   " cm (grey: disks)")
    left.legend(loc="upper center", ncol=2)
    lengths = errors.lengths * _CM
    right.plot(lengths, 100 * errors.inner, color="k", label="inner volume (dots: cells in a)")
    right.plot(lengths, 100 * errors.outer, color="0.5", ls="--", label="outer volume")
    for level in (0.3, -0.3):
        right.axhline(level, color="tab:red", ls=":", lw=1,
                      label="paper: < 0.3 %" if level > 0 else None)
    right.axvline(apam.contact_length * _CM, color="0.4", ls=":", lw=0.8)
    right.set_xlabel("cell length l (cm); dotted: 2 L0/pi")
    right.set_ylabel("(arc - BVP) / BVP (%)")
    right.set_title("(b) the arc model's volume error")
    right.legend(loc="lower left")
    return _save(figure, path)


def plot_fig5(curves: VolumeCurves, path: Path) -> Path:
    """Fig. 5: V_in and V_out against length, the contact boundary and L_crit marked."""
    plt = _pyplot()
    figure, axis = plt.subplots(figsize=(5.6, 3.6))
    cm3 = 1e6
    axis.plot(curves.lengths * _CM, curves.inner * cm3, label="inner chamber V_in")
    axis.plot(curves.lengths * _CM, curves.outer * cm3, label="outer chamber V_out")
    axis.axvline(curves.contact_length * _CM, color="0.4", ls=":",
                 label=f"contact boundary 2 L0/pi = {curves.contact_length * _CM:.2f} cm")
    axis.axvline(curves.critical_length * _CM, color="tab:blue", ls="--",
                 label=f"L_crit (max V_out) = {curves.critical_length * _CM:.2f} cm")
    axis.set_xlabel("cell length L (cm)")
    axis.set_ylabel("volume (cm³)")
    axis.set_title("Chamber volumes of one cell (arc model), R = 2.54 cm, L0 = 3.81 cm")
    axis.legend(loc="upper left")
    return _save(figure, path)


def plot_fig6(apam: Apam, grid: RestLengthGrid, p_out_levels: Sequence[float], path: Path) -> Path:
    """Fig. 6: (a) rest length against p_in at constant p_out, (b) constant-length contours."""
    plt = _pyplot()
    figure, (left, right) = plt.subplots(1, 2, figsize=(9.0, 3.6))
    for p_out in p_out_levels:
        p_in = np.linspace(grid.p_in[0], min(p_out, grid.p_in[-1]), 300)[:-1]
        left.plot(p_in * _KPA, np.asarray(apam.rest_length(p_in, p_out)) * _CM,
                  label=f"p_out = {p_out * _KPA:g} kPa")
    left.axhline(apam.critical_length * _CM, color="tab:blue", lw=2, alpha=0.5,
                 label=f"L_crit = {apam.critical_length * _CM:.2f} cm")
    left.set_xlabel("inner pressure p_in (kPa)")
    left.set_ylabel("zero-load length (cm)")
    left.set_title("(a) rest length, constant-pressure curves")
    left.legend(loc="upper left")
    levels = np.arange(0.5, apam.max_length * _CM, 0.5)
    filled = right.contourf(grid.p_in * _KPA, grid.p_out * _KPA, grid.length * _CM, levels=40,
                            cmap="viridis")
    lines = right.contour(grid.p_in * _KPA, grid.p_out * _KPA, grid.length * _CM, levels=levels,
                          colors="white", linewidths=0.8)
    right.clabel(lines, fmt="%.1f", fontsize=7)
    right.plot([0, 0], [0, grid.p_out[-1] * _KPA], color="tab:blue", lw=2)
    right.text(-2, grid.p_out[-1] * _KPA * 0.6, "L_crit:\np_in = 0", color="white", ha="right",
               va="top", fontsize=7.5)
    top = min(grid.p_in[-1], grid.p_out[-1])
    right.fill_between([0, top * _KPA], [0, top * _KPA], [0, 0], color="0.85")
    right.text(top * _KPA * 0.97, 2, "p_out <= p_in:\nno outer\nchamber", ha="right", va="bottom",
               fontsize=7)
    right.set_xlabel("inner pressure p_in (kPa)")
    right.set_ylabel("outer pressure p_out (kPa)")
    right.set_title("(b) constant-length contours (cm): straight lines")
    figure.colorbar(filled, ax=right, label="zero-load length (cm)", ticks=levels[::1])
    return _save(figure, path)


def _region_fill(axis, regions: Sequence[ReachableRegion]) -> None:
    colours = dict(zip(PAPER_MATERIALS, _MATERIAL_COLOURS, strict=True))
    colours = {_MATERIAL_LABELS[name]: colour for name, colour in colours.items()}
    for region in sorted(regions, key=lambda r: -r.limits.outer_max):  # widest below
        colour = colours.get(region.label, "tab:gray")
        axis.fill_between(region.lengths * _CM, region.min_stiffness * _N_PER_CM,
                          region.max_stiffness * _N_PER_CM, color=colour, alpha=0.18, lw=0)
        axis.plot(region.lengths * _CM, region.max_stiffness * _N_PER_CM, color=colour, lw=2.5,
                  label=f"reachable, {region.label}")


def plot_fig7(contours: Sequence[PressureContour], regions: Sequence[ReachableRegion],
              apam: Apam, path: Path) -> Path:
    """Fig. 7: stiffness against zero-load length, constant-pressure curves, reachable regions."""
    plt = _pyplot()
    figure, axis = plt.subplots(figsize=(6.6, 4.2))
    _region_fill(axis, regions)
    stack = min(float(region.lengths[0]) for region in regions)
    for contour in contours:
        style = "-" if contour.chamber == "p_out" else "--"
        colour = "tab:blue" if contour.chamber == "p_out" else "tab:red"
        # below the disk stack the actuator cannot be: those zero-load lengths are not drawn
        shown = np.where(contour.lengths >= stack, contour.stiffnesses * _N_PER_CM, np.nan)
        axis.plot(contour.lengths * _CM, shown, style, color=colour, lw=0.9)
        visible = np.flatnonzero(np.isfinite(shown) & (shown < 140))
        if visible.size:
            first = visible[np.argmin(contour.lengths[visible])]
            i = first if contour.chamber == "p_out" else visible[len(visible) // 2]
            axis.annotate(f"{contour.pressure * _KPA:g}", (contour.lengths[i] * _CM, shown[i]),
                          fontsize=7, color=colour, xytext=(-3, 3) if i == first else (2, 2),
                          textcoords="offset points", ha="right" if i == first else "left")
    axis.plot([], [], "-", color="tab:blue", lw=0.9, label="constant p_out (kPa), p_in varies")
    axis.plot([], [], "--", color="tab:red", lw=0.9, label="constant p_in (kPa), p_out varies")
    axis.axvline(apam.contact_length * _CM, color="0.4", ls=":", lw=0.8,
                 label="contact boundary (d²V/dL² steps)")
    axis.set_ylim(0, 150)
    axis.set_xlim(0, apam.max_length * _CM)
    axis.set_xlabel("zero-load length (cm)")
    axis.set_ylabel("stiffness dT/dL (N/cm)")
    axis.set_title("Stiffness and zero-load length of one cell; curves within reinforced nylon's "
                   "limits")
    axis.legend(loc="upper left", framealpha=0.9)
    return _save(figure, path)


def plot_fig10(curves_a: Sequence[LoadCurve], curves_b: Sequence[LoadCurve], apam: Apam,
               path: Path) -> Path:
    """Fig. 10 (model only): tension against length, (a) p_in swept, (b) p_out swept."""
    plt = _pyplot()
    figure, axes = plt.subplots(1, 2, figsize=(9.0, 3.5), sharey=True)
    for axis, curves, title in (
            (axes[0], curves_a, f"(a) p_out = {curves_a[0].p_out * _KPA:g} kPa, p_in increasing"),
            (axes[1], curves_b, f"(b) p_in = {curves_b[0].p_in * _KPA:g} kPa, p_out changing")):
        for curve in curves:
            label = (f"p_in = {curve.p_in * _KPA:g} kPa" if axis is axes[0]
                     else f"p_out = {curve.p_out * _KPA:g} kPa")
            axis.plot(curve.lengths * _CM, curve.tension, label=label)
        axis.axhline(0, color="k", lw=0.6)
        axis.axvline(apam.critical_length * _CM, color="tab:blue", ls="--", lw=0.8,
                     label=f"L_crit = {apam.critical_length * _CM:.2f} cm")
        axis.set_title(title)
        axis.set_xlabel("cell length L (cm)")
        axis.set_ylim(-60, 100)
        axis.legend(loc="upper left")
    axes[0].set_ylabel("tension T (N), > 0 pulls")
    return _save(figure, path)


def plot_fig11(regions: Sequence[ReachableRegion], demos: Demonstrations, apam: Apam,
               path: Path) -> Path:
    """Fig. 11: the reachable length-stiffness regions and the paper's two demonstrations,
    and (b) the pressures that realise the demonstrations."""
    plt = _pyplot()
    figure, (left, right) = plt.subplots(1, 2, figsize=(9.0, 3.8))
    _region_fill(left, regions)
    label = f"{demos.held_stiffness * _N_PER_CM:g} N/cm held, length increasing"
    for low, high in demos.length_intervals:
        left.plot([low * _CM, high * _CM], [demos.held_stiffness * _N_PER_CM] * 2, color="k",
                  lw=2.2, label=label)
        label = None
    k_min, k_max = demos.stiffness_interval
    left.plot([demos.held_length * _CM] * 2, [k_min * _N_PER_CM, k_max * _N_PER_CM], color="m",
              lw=2.2, label=f"{demos.held_length * _CM:g} cm held, stiffness increasing")
    left.annotate("LDPE: 20 N/cm is out of reach just above\n2 L0/pi, where d²V/dL² steps",
                  (apam.contact_length * _CM * 1.01, demos.held_stiffness * _N_PER_CM * 0.97),
                  xytext=(0.55, 3), fontsize=7, va="bottom",
                  arrowprops={"arrowstyle": "->", "lw": 0.8})
    left.set_ylim(0, 150)
    left.set_xlim(0, apam.max_length * _CM)
    left.set_xlabel("zero-load length (cm)")
    left.set_ylabel("stiffness (N/cm)")
    left.set_title(f"(a) reachable region of one cell; demos within "
                   f"{demos.label}")
    left.legend(loc="upper left", framealpha=0.9)
    # (b) the pressures of both demonstrations in the pressure plane
    limits = demos.limits
    for region, colour in zip(regions, _MATERIAL_COLOURS, strict=False):
        box = region.limits
        right.add_patch(plt.Rectangle((box.inner_min * _KPA, 0), (box.inner_max - box.inner_min)
                                      * _KPA, box.outer_max * _KPA, fill=False, ec=colour, lw=1.5,
                                      label=f"limits, {region.label}"))
    first = True
    for low, high in demos.length_intervals:
        lengths = np.linspace(low, min(high, apam.max_length * (1 - 1e-6)), 300)
        p_in, p_out = apam.pressures_for(lengths, 0.0, demos.held_stiffness)
        right.plot(np.asarray(p_in) * _KPA, np.asarray(p_out) * _KPA, color="k", lw=2,
                   label=f"{demos.held_stiffness * _N_PER_CM:g} N/cm held, L (cm) marked"
                   if first else None)
        first = False
    marks = [L for L in (0.005, 0.01, 0.015, 0.02, 0.0243, 0.03, 0.035)
             if any(low <= L <= high for low, high in demos.length_intervals)]
    p_in, p_out = apam.pressures_for(np.array(marks), 0.0, demos.held_stiffness)
    right.plot(np.asarray(p_in) * _KPA, np.asarray(p_out) * _KPA, "o", color="k", ms=3.5)
    for L, x, y in zip(marks, np.asarray(p_in), np.asarray(p_out), strict=True):
        right.annotate(f"{L * _CM:g}", (x * _KPA, y * _KPA), fontsize=7, xytext=(-4, 3),
                       textcoords="offset points", ha="right")
    scale = np.linspace(0, 1, 2)
    right.plot(demos.stiff_pressures[0] * scale * _KPA, demos.stiff_pressures[1] * scale * _KPA,
               color="m", lw=2, label=f"{demos.held_length * _CM:g} cm held (k from 0 up)")
    right.set_xlim(limits.inner_min * _KPA * 1.05, limits.outer_max * _KPA * 1.1)
    right.set_ylim(-2, limits.outer_max * _KPA * 1.1)
    right.set_xlabel("inner pressure p_in (kPa)")
    right.set_ylabel("outer pressure p_out (kPa)")
    right.set_title("(b) the demonstrations' pressures")
    right.legend(loc="upper left", framealpha=0.9)
    return _save(figure, path)


def plot_fig12(apam: Apam, limits: ChamberLimits, default_stack: float, path: Path) -> Path:
    """Fig. 12: the strain against the disk stack per cell, with the paper's measurement."""
    plt = _pyplot()
    figure, (left, right) = plt.subplots(1, 2, figsize=(9.0, 3.4))
    L0 = apam.membrane_length
    stacks = np.geomspace(0.0005, 2 * L0 / np.pi * 0.99, 200)
    strains = [strain_range(apam, limits, min_cell_length=s).strain for s in stacks]
    left.semilogx(stacks * 1e3, np.array(strains) * 100, color="k",
                  label="model: L0 / stack - 1 (any cell count)")
    left.axhline(PAPER_STRAIN * 100, color="tab:red", ls="--", label="paper: ~1400 %")
    marks = (("scenes' default", default_stack, "tab:blue"),
             ("paper's 9 mm / 4 cells", PAPER_SHORTEST / PAPER_CELLS, "tab:red"))
    for name, stack, colour in marks:
        value = strain_range(apam, limits, min_cell_length=stack).strain
        left.plot(stack * 1e3, value * 100, "o", color=colour,
                  label=f"{name}: {stack * 1e3:.2f} mm, {value:.0%}")
    left.set_xticks([0.5, 1, 2, 5, 10, 20], ["0.5", "1", "2", "5", "10", "20"])
    left.set_ylim(0, 4000)
    left.set_xlabel("collapsed cell length, disk stack (mm)")
    left.set_ylabel("strain (L_max - L_min) / L_min (%)")
    left.set_title(f"(a) strain from the model's limits, L0 = {L0 * _CM:g} cm")
    left.legend(loc="upper right")
    cases = [
        (f"model, {default_stack * 1e3:g} mm stack",
         strain_range(apam, limits, min_cell_length=default_stack)),
        ("model, paper's 9 mm",
         strain_range(apam, limits, min_cell_length=PAPER_SHORTEST / PAPER_CELLS)),
        ("paper, measured", StrainRange(PAPER_SHORTEST, PAPER_LONGEST)),
    ]
    for row, (_, case) in enumerate(cases):
        right.barh(row, case.min_length * 1e3, color="0.35")
        right.barh(row, case.max_length * 1e3, color="tab:green", alpha=0.35)
        right.text(case.max_length * 1e3 + 2, row, f"{case.min_length * 1e3:.0f} to "
                   f"{case.max_length * 1e3:.0f} mm, {case.strain:.0%}", va="center", fontsize=8)
    right.set_yticks(range(len(cases)), [name for name, _ in cases])
    right.set_xlim(0, 260)
    right.set_xlabel(f"actuator length, {apam.cells} cells (mm); dark: collapsed")
    right.set_title("(b) shortest and longest lengths")
    right.grid(False, axis="y")
    return _save(figure, path)


def plot_fig14(cell: BendingCell, path: Path, cells: int = FIG14_CELLS) -> Path:
    """Fig. 14 from the model: the bending device with one outer chamber pressurised (shaded,
    the +x side of every cell), its inner chamber inflated (a: it bends toward the
    chamber) and under vacuum (b: away from it), each cell at rest without gravity
    (``bending.settled_device``)."""
    plt = _pyplot()
    figure, axes = plt.subplots(1, 2, figsize=(7.0, 4.2))
    R = cell.radius
    titles = ("(a) inner chamber inflated: toward the chamber", "(b) inner chamber under vacuum: away from it")
    for axis, (p_in, p_chamber), title in zip(axes, FIG14_CASES, titles, strict=True):
        poses = settled_device(cell, cells, p_in, planar_chambers(p_chamber, 0.0))
        centres, angles = poses[:, :2], poses[:, 2]
        sides = np.column_stack([np.cos(angles), np.sin(angles)])

        def edge(x: float, centres=centres, sides=sides) -> np.ndarray:
            return centres + x * sides

        for i in range(cells):  # the pressurised chamber's sector (x from R/2 to R) of each cell
            quad = np.array([edge(R / 2)[i], edge(R)[i], edge(R)[i + 1], edge(R / 2)[i + 1]])
            axis.fill(*(_CM * quad).T, color="tab:red", alpha=0.35, linewidth=0)
        for x in (-R, R):  # the membrane's edge strips
            axis.plot(*(_CM * edge(x)).T, color="0.25", linewidth=1.0)
        axis.plot(*(_CM * centres).T, color="tab:blue", linewidth=0.8, linestyle="--")
        for i in range(cells + 1):
            disk = np.array([edge(-R)[i], edge(R)[i]])
            axis.plot(*(_CM * disk).T, color="black", linewidth=2.5 if i else 4.0, solid_capstyle="butt")
        bend = np.degrees(-angles[-1])
        axis.set_title(f"{title}\np_in = {p_in * _KPA:+.0f} kPa, chamber {p_chamber * _KPA:.0f} kPa: "
                       f"{bend:+.1f} deg", fontsize=8)
        axis.set_aspect("equal")
        axis.set_xlabel("x (cm)")
        axis.set_ylabel("y (cm)")
    limits = [max(abs(v) for a in axes for v in a.get_xlim())]
    for axis in axes:
        axis.set_xlim(-limits[0], limits[0])
    axes[1].set_ylim(axes[0].get_ylim())
    return _save(figure, path)


def plot_fig14_frames(cell: BendingCell, path: Path, cells: int = FIG14_CELLS) -> Path:
    """Fig. 14 simulated: the device of ``plot_fig14`` in the simulator
    (``sim.bending_world``, without gravity), driven from straight to each configuration
    and left 6 s to settle, drawn as the env draws it (``render.bender_frames``)."""
    import dataclasses

    from apam_gym.render.bender_frames import device_frame
    from apam_gym.scene import BendingDevice
    from apam_gym.sim.bending_world import BendingWorld

    plt = _pyplot()
    device = BendingDevice(cells=cells, radius=cell.radius, membrane_length=cell.membrane_length,
                           min_cell_length=cell.min_cell_length, gravity=None)
    figure, axes = plt.subplots(1, 2, figsize=(7.0, 3.6))
    titles = ("(a) inflated: toward the chamber", "(b) under vacuum: away from it")
    for axis, (p_in, p_chamber), title in zip(axes, FIG14_CASES, titles, strict=True):
        world = BendingWorld(dataclasses.replace(device))
        for _ in range(300):
            world.step([p_in, *planar_chambers(p_chamber, 0.0)])
        poses = world.poses[0]
        frame = device_frame(device, poses, None, (p_in, p_chamber, 0.0))
        axis.imshow(frame[150:])
        axis.set_axis_off()
        axis.set_title(f"{title}: {np.degrees(-poses[-1, 2]):+.1f} deg", fontsize=8)
    return _save(figure, path)


def write_figures(out: str | Path, *, min_cell_length: float | None = None) -> list[Path]:
    """Write fig03_membrane.png ... fig14_bending.png into ``out`` (created if needed); returns
    their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cell, actuator = paper_apam(), paper_apam(PAPER_CELLS)
    stack = _min_cell_length(cell, min_cell_length)
    nylon = MATERIALS["reinforced_nylon"]
    regions = [reachable_region(cell, material, min_cell_length=stack)
               for material in PAPER_MATERIALS]
    p_in = np.linspace(VACUUM_PA, nylon.inner_max, 241)
    p_out = np.linspace(0.0, nylon.outer_max, 161)
    curves_a, curves_b = fig10_pressures()
    lengths = np.linspace(stack, cell.max_length, 600)[:-1]
    return [
        plot_fig3(membrane_profiles(cell, FIG3_CELL_LENGTHS),
                  arc_volume_error(cell, np.linspace(0.002, cell.membrane_length, 300)[:-1]), cell,
                  out / "fig03_membrane.png"),
        plot_fig5(volume_curves(cell), out / "fig05_volumes.png"),
        plot_fig6(cell, rest_length_grid(cell, p_in, p_out), (5e3, 10e3, 20e3, 35e3, 50e3),
                  out / "fig06_rest_length.png"),
        plot_fig7(pressure_contours(cell, nylon, (-80e3, -40e3, -20e3, 0.0, 10e3, 20e3, 35e3),
                                    (10e3, 20e3, 30e3, 40e3, 50e3)),
                  regions, cell, out / "fig07_stiffness.png"),
        plot_fig10(load_curves(cell, curves_a, lengths), load_curves(cell, curves_b, lengths),
                   cell, out / "fig10_load.png"),
        plot_fig11(regions, demonstrations(cell, "reinforced_nylon", min_cell_length=stack), cell,
                   out / "fig11_length_stiffness.png"),
        plot_fig12(actuator, nylon, stack, out / "fig12_strain.png"),
        plot_fig14(BendingCell(radius=cell.radius, membrane_length=cell.membrane_length, min_cell_length=stack),
                   out / "fig14_bending.png"),
        plot_fig14_frames(BendingCell(radius=cell.radius, membrane_length=cell.membrane_length,
                                      min_cell_length=stack), out / "fig14_frames.png"),
    ]


def main(out: str | Path = "docs/paper") -> None:
    """``python -m apam_gym.reports.bench paper``: write the figures, print the table and the time."""
    started = time.perf_counter()
    paths = write_figures(out)
    print(summary_table())
    print()
    print(f"{len(paths)} figures written to {out} in {time.perf_counter() - started:.1f} s: "
          + ", ".join(path.name for path in paths))
