"""learn.html: the variation modes learned from a batch of measured parts, each drawn as the
deviation along the normal it makes at three standard deviations (mm), with its share of the
variance; and the parts' fits. Plots need matplotlib (left out, with a note, without it)."""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from .report import STYLE, figure_png, html_table, pyplot


def mode_figure(vertices, deviation_mm, title) -> str | None:
    """A top view of the part coloured by a deviation field (mm), as a base64 PNG."""
    plt = pyplot()
    if plt is None:
        return None
    V = np.asarray(vertices)
    axes = np.argsort(np.ptp(V, axis=0))[::-1][:2]           # the two largest extents
    lim = float(np.max(np.abs(deviation_mm))) or 1.0
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    sc = ax.scatter(V[:, axes[0]], V[:, axes[1]], c=deviation_mm, cmap="coolwarm", vmin=-lim, vmax=lim, s=2,
                    linewidths=0)
    ax.set_aspect("equal")
    ax.set_xlabel(f"{'xyz'[axes[0]]} (mm)")
    ax.set_ylabel(f"{'xyz'[axes[1]]} (mm)")
    ax.set_title(title + " (top view)", fontsize=10)
    fig.colorbar(sc, ax=ax, label="deviation along the normal (mm)")
    return figure_png(fig)


def measured_mode(info) -> str:
    """How the mode's deviation is measured, as a word before "deviation"."""
    return {"restrained": "restrained", "locators": "located", "best_fit": "best-fit"}.get(
        info.get("reference", "nominal"), "free")


def write_learn_report(path: Path, model, mode_fields, parts: list, info: dict) -> Path:
    """Write learn.html. ``mode_fields``: per mode the deviation (V,) at +3 sigma; ``parts``: rows of
    the fits (name, verdict, residual, coverage)."""
    out = [f"<h1>PSE Variation — learned variation of {int(model.parts)} measured parts</h1>",
           f"<p>Study: {html.escape(info['study'])}. Each part was fitted without the zones' limits (point "
           "to surface for scans, corresponding vertices for the part's own mesh); the mean and covariance of "
           "the fitted control moves give the modes below. <code>[sampling] method = \"learned\", model = "
           "\"learn.npz\"</code> generates variants from this distribution.</p>",
           f"<p class='big'>{100 * info['outside_zones_share']:.1f} % of the learned distribution moves a control "
           "point beyond its zone" + (" — the measured process varies more than the design's zones allow."
                                     if info["outside_zones_share"] > 0 else ".") + "</p>"]
    out.append("<h2>Modes</h2>")
    for i, (share, var, field) in enumerate(zip(model.explained, model.variances, mode_fields)):
        img = mode_figure(info["vertices"], field, f"mode {i + 1}: {100 * share:.1f} % of the variance, "
                                                   "shown at +3 sigma")
        out.append(f"<h3>Mode {i + 1} — {100 * share:.1f} % of the shape variance (sigma {np.sqrt(var):.4f} mm "
                   f"RMS over the part; {measured_mode(info)} deviation up to {np.max(np.abs(field)):.3f} mm at 3 sigma)</h3>")
        if img:
            out.append(f'<img src="data:image/png;base64,{img}" alt="mode {i + 1}">')
    out.append("<h2>Parts</h2>")
    measured = {"restrained": "restrained in its fixture", "locators": "on its locators",
                "best_fit": "best fitted"}.get(info.get("reference", "nominal"), "nominal")
    out.append(f"<p>Deviations measured as the study measures them: {measured}.</p>")
    out.append(html_table(["file", "verdict", "residual RMS (mm)", "coverage", "largest deviation (mm)", "rho"],
                      [(html.escape(p["file"]), html.escape(p["verdict"]), f"{p['residual_rms_mm']:.4f}",
                        f"{100 * p['coverage']:.0f} %", f"{p.get('largest_mm', float('nan')):.4f}",
                        f"{p.get('rho', float('nan')):.3f}") for p in parts]))
    plt = pyplot()
    if plt is None:
        out.append("<p><em>matplotlib is not available: the mode plots are left out.</em></p>")
    path.write_text(f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>PSE Variation: learned modes</title>"
                    f"<style>{STYLE}</style></head><body>{''.join(out)}</body></html>", encoding="utf-8")
    return path
