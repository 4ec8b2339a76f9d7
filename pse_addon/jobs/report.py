"""The self-contained study report (report.html, images inlined) and the
contact sheet, with matplotlib (plots are left out, with a note, without it)."""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import numpy as np

from ... import core


def pyplot():
    """``matplotlib.pyplot`` (Agg), imported at the first plot, so that a run refused before its report
    leaves nothing behind (matplotlib writes its caches under the home folder); None without it."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover - a Blender without matplotlib
        return None
    return plt


STYLE = ("body{font-family:sans-serif;max-width:980px;margin:2em auto;color:#222}"
          "table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #ccc;padding:3px 8px;"
          "text-align:right}th{background:#eee}img{max-width:100%}.big{font-size:1.3em}"
          ".small{color:#777;font-size:0.85em}.hero{border:1px solid #ddd}"
          ".row{display:flex;gap:1em}.half{flex:1;margin:0}")


def contact_sheet(images, rho, path: Path, columns=4, exaggeration=1.0) -> Path | None:
    """A grid of variant renders labelled with their rho; None without matplotlib."""
    plt = pyplot()
    if plt is None or not images:
        return None
    rows = -(-len(images) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(3.2 * columns, 2.6 * rows), dpi=100)
    axes = np.atleast_1d(axes).ravel()
    for ax in axes:
        ax.axis("off")
    for q, (ax, img) in enumerate(zip(axes, images)):
        ax.imshow(plt.imread(str(img)))
        ok = rho[q] <= 1.0
        ax.set_title(f"variant {q + 1}   ρ = {rho[q]:.3f}" + ("" if ok else "  (out)"),
                     fontsize=10, color="black" if ok else "firebrick")
    fig.suptitle(f"Variants (frame f shows variant f), deformation × {exaggeration:g}; "
                 "ρ = largest deviation / limit", fontsize=11)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def figure_png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    pyplot().close(fig)
    return base64.b64encode(buf.getvalue()).decode()


def img_file(path) -> str | None:
    if path is None or not Path(path).is_file():
        return None
    return base64.b64encode(Path(path).read_bytes()).decode()


def rho_histogram(rho) -> str | None:
    plt = pyplot()
    if plt is None:
        return None
    fig, ax = plt.subplots(figsize=(6.4, 3.2))
    ax.hist(rho, bins=60, color="#4a78c2")
    ax.axvline(1.0, color="firebrick", lw=2, label="limit (ρ = 1)")
    ax.set_xlabel("ρ = max deviation / limit over the part")
    ax.set_ylabel("variants")
    ax.legend()
    return figure_png(fig)


def measure_histogram(name, values, m) -> str | None:
    """Histogram of one measure with LSL, USL and the nominal drawn."""
    plt = pyplot()
    if plt is None:
        return None
    fig, ax = plt.subplots(figsize=(6.4, 2.8))
    ax.hist(values, bins=60, color="#4a78c2")
    for x, label, style in ((m["lsl"], "LSL", "--"), (m["usl"], "USL", "--"), (m["nominal"], "nominal", ":")):
        ax.axvline(x, color="firebrick" if label != "nominal" else "black", ls=style, lw=1.8, label=f"{label} {x:g}")
    ax.set_xlabel(f"{name} ({'gap' if m['kind'] == 'gap' else 'deviation'}, mm)")
    ax.set_ylabel("variants")
    ax.legend(fontsize=8)
    return figure_png(fig)


def _measures_section(summary, bundle) -> str:
    measures = summary.get("measures") or {}
    if not measures:
        return ""
    ref = summary.get("reference", {})
    parts = ["<h2>Measures</h2>", f"<p>Taken with the study's reference: {html.escape(ref.get('description', 'nominal'))}."
             " Cp = (USL − LSL) / 6σ, Cpk = min(USL − mean, mean − LSL) / 3σ; the share out of spec with its "
             "95 % Clopper–Pearson interval.</p>"]
    rows = []
    for name, m in measures.items():
        lo, hi = m["out_of_spec_ci95"]
        rows.append((html.escape(name), m["kind"], f"{m['nominal']:.3f}", f"{m['lsl']:g} / {m['usl']:g}",
                     f"{m['mean']:.4f}", f"{m['std']:.4f}", f"{m['min']:.3f} … {m['max']:.3f}",
                     f"{m['cp']:.2f}", f"{m['cpk']:.2f}",
                     f"{100 * m['out_of_spec']:.3f} % ({100 * lo:.3f} – {100 * hi:.3f} %): "
                     f"{html.escape(core.reference.measures.out_of_spec_text(m))}"))
    parts.append(html_table(["measure", "kind", "nominal", "LSL / USL", "mean", "std", "min … max", "Cp", "Cpk",
                         "out of spec (95 % CI)"], rows))
    names = [str(n) for n in bundle.arrays.get("measure_names", [])]
    for name, m in measures.items():
        parts.append(f"<h3>{html.escape(name)}</h3>")
        if name in names:
            img = measure_histogram(name, bundle.arrays["measure_values"][:, names.index(name)], m)
            if img:
                parts.append(f'<img src="data:image/png;base64,{img}" alt="histogram of {html.escape(name)}">')
        c = m["contributors"]
        cells = [f"P<sub>{''.join(map(str, x['ijk']))}</sub> {100 * x['share']:.1f} %" for x in c["control_points"]]
        parts.append("<p>Contributors (share of the variance): " + ", ".join(cells) + "</p>")
        if c.get("operations"):
            ops = [f"{o['pattern']} {o['change_mm']:+.3f} mm" for o in c["operations"]]
            parts.append("<p class='small'>Change at each operation's zone-fitting amplitude: "
                         + ", ".join(ops) + "</p>")
    return "".join(parts)


def _states_section(s, images) -> str:
    """Free and restrained results side by side (a compliant study in its fixture)."""
    free, held = s.get("free_state"), s.get("restrained_state")
    if not free or not held:
        return ""
    fix = s["reference"].get("fixture", [])
    mat = s.get("material") or {}
    parts = ["<h2>Free and restrained</h2>",
             f"<p>The tolerance applies to the part as held in its fixture ({len(fix)} fixture DOFs: "
             f"{sum(f['kind'] == 'locator' for f in fix)} locators, {sum(f['kind'] == 'clamp' for f in fix)} clamps; "
             f"shells {shells_text(mat)}; "
             "CalculiX influence coefficients). The same variants in both states:</p>",
             html_table(["state", "part-level yield", "95 % CI", "ρ max", "ρ mean", "ρ p99", "largest exceedance"], [
                 (name, f"{100 * st['yield']:.2f} %", f"{100 * st['ci95'][0]:.2f} – {100 * st['ci95'][1]:.2f} %",
                  f"{st['rho_max']:.3f}", f"{st['rho_mean']:.3f}", f"{st['rho_p99']:.3f}",
                  f"{100 * st['max_exceed_prob']:.3f} %") for name, st in (("free", free), ("restrained", held))])]
    cells = []
    held_caption = ("restrained state: exceedance probability, bright = most often out" if images.get("risk_kind") == "RISK"
                    else "restrained state: no vertex ever out; std / limit, bright = largest spread")
    free_caption = (f"free state: exceedance probability (bright = {100 * free['max_exceed_prob']:.3f} %, "
                    "dark = never out)")
    for key, caption in (("risk_map_free", free_caption), ("risk_map", held_caption)):
        img = img_file(images.get(key))
        if img:
            cells.append(f'<td><img src="data:image/png;base64,{img}" alt="{caption} risk map" '
                         f'style="max-width:470px"><br>{caption}</td>')
    if cells:
        parts.append("<table><tr>" + "".join(cells) + "</tr></table>")
    parts.append(html_table(["fixture DOF", "kind", "point (mm)", "direction", "snap (mm)"], [
        (html.escape(f["name"]), f["kind"], ", ".join(f"{x:.2f}" for x in f["point"]),
         "xyz"[int(np.argmax(np.abs(f["direction"])))] + ("+" if max(f["direction"]) > 0 else "−"),
         f"{f['snap_mm']:.2f}") for f in fix]))
    return "".join(parts)


def _statistics_note(s, bundle) -> str:
    """Whether per-vertex statistics are exact, with the sampled check column, or estimates."""
    if s.get("statistics") != "exact":
        se = s["risk"].get("max_exceed_prob_se") or 0.0
        return (f"<p class='small'>Per-vertex statistics are Monte Carlo estimates over {s['yield']['samples']} "
                f"variants (standard error of the exceedance up to {100 * se:.3f} %).</p>")
    c = s.get("statistics_check") or {}
    note = (f"<p>Per-vertex mean, std, exceedance, Cp and Cpk are <b>exact</b> (closed form: the moves are "
            f"Gaussian and untruncated, so every deviation is Gaussian). Check: the sampled exceedance lies inside "
            f"the exact value's 95 % binomial interval at {100 * c.get('inside_binomial_interval', 1):.1f} % of "
            f"the vertices (largest difference {100 * c.get('max_abs_difference', 0):.3f} %).</p>")
    exact = bundle.arrays.get("exceed_prob")
    sampled = bundle.arrays.get("exceed_prob_sampled")
    if exact is None or sampled is None:
        return note
    order = np.argsort(-np.nan_to_num(exact))[:8]
    Q = s["yield"]["samples"]
    rows = [(int(v), f"{100 * exact[v]:.4f} %", f"{100 * sampled[v]:.4f} %",
             f"± {196 * np.sqrt(max(exact[v] * (1 - exact[v]), 0) / Q):.4f} %") for v in order]
    return note + html_table(["vertex", "exceedance (exact)", "sampled", "95 % sampling band"], rows)


def shells_text(material: dict) -> str:
    """A part's shells in words: ``t = 1.2 mm, E = 210000 MPa, ν = 0.3``, or each of a deck's
    sections: ``WEB t = 1.95 mm, FLANGE t = 0.8 mm (E = 210000 MPa, ν = 0.3)``."""
    sections = material.get("sections") or []
    if not sections:
        return (f"t = {material.get('thickness', 0):g} mm, E = {material.get('E', 0):g} MPa, "
                f"ν = {material.get('nu', 0):g}")
    values = {(s["E"], s["nu"]) for s in sections}
    each = ", ".join(f"{html.escape(s['set'])} t = {s['thickness']:g} mm" for s in sections)
    if len(values) == 1:
        E, nu = values.pop()
        return f"{each} (E = {E:g} MPa, ν = {nu:g})"
    return ", ".join(f"{html.escape(s['set'])} t = {s['thickness']:g} mm, E = {s['E']:g} MPa" for s in sections)


def html_table(headers, rows) -> str:
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def radii_table(counts, radii, frozen) -> str:
    """The layout of the paper's Table II: one (CP, radius) column pair per j."""
    l1, m1, n1 = counts
    R = np.asarray(radii).reshape(counts)
    F = np.asarray(frozen).reshape(counts)
    headers = []
    for _ in range(m1):
        headers += ["CP", "Radius (mm)"]
    rows = []
    for i in range(l1):
        for k in range(n1):
            row = []
            for j in range(m1):
                row += [f"P<sub>{i}{j}{k}</sub>", "frozen" if F[i, j, k] else f"{R[i, j, k]:.3f}"]
            rows.append(row)
    return html_table(headers, rows)


def sweep_plot(rows, path: Path) -> Path | None:
    """Reference-fit residual and variation amplitude against the number of control points."""
    plt = pyplot()
    if plt is None or not rows:
        return None
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.6))
    sweep = [r for r in rows if r.get("role", "sweep") == "sweep"]
    for basis, marker in (("bezier", "o"), ("bspline", "s")):
        rs = sorted((r for r in sweep if r["basis"] == basis), key=lambda r: r["g"])
        if not rs:
            continue
        g = [r["g"] for r in rs]
        a1.plot(g, [r["reference_fit_rms_mm"] for r in rs], marker=marker, label=f"{basis} n x n x n")
        a2.plot(g, [r["rms_variation_mm"] for r in rs], marker=marker, label=f"{basis} n x n x n")
    for role, style in (("neighbour", dict(marker="^", color="darkorange", s=45, zorder=3)),
                        ("study", dict(marker="*", color="firebrick", s=220, zorder=4))):
        rs = [r for r in rows if r.get("role") == role]
        if rs:
            label = "the study's envelope" if role == "study" else "its neighbours (±1 point per axis)"
            a1.scatter([r["g"] for r in rs], [r["reference_fit_rms_mm"] for r in rs], label=label, **style)
            a2.scatter([r["g"] for r in rs], [r["rms_variation_mm"] for r in rs], label=label, **style)
    a1.set_xscale("log"); a1.set_yscale("log")
    a1.set_xlabel("control points g"); a1.set_ylabel("reference fit residual RMS (mm)")
    a2.set_xscale("log")
    a2.set_xlabel("control points g"); a2.set_ylabel("variation RMS (mm)")
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
        a.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _sweep_section(rows, plot_path) -> str:
    parts = ["<h2>Resolution sweep</h2><p>Each envelope: its radii, the RMS normal deviation of its sampled "
             "variants, and how closely it can reproduce a smooth reference deformation (unconstrained fit).</p>"]
    parts.append("<p>First the study's own envelope (★), then its neighbours with one control point more and "
                 "one less along each axis, then the default sweep.</p>")
    measured = {r.get("reference", "nominal") for r in rows}
    if measured != {"nominal"}:
        parts.append(f"<p>Zones and variation measured as the study measures its deviations: "
                     f"{html.escape(', '.join(sorted(measured)))} (the datums rebuilt for each envelope).</p>")
    parts.append(html_table(["envelope", "g", "radius min / mean / max (mm)", "variation RMS (mm)",
                         "reference fit RMS (mm)"], [
        (("<b>★ " if r.get("role") == "study" else "") + html.escape(r["label"])
         + ("</b>" if r.get("role") == "study" else ""), r["g"],
         f"{r['radius_min_mm']:.3f} / {r['radius_mean_mm']:.3f} / {r['radius_max_mm']:.3f}",
         f"{r['rms_variation_mm']:.4f}", f"{r['reference_fit_rms_mm']:.4f}") for r in rows]))
    img = img_file(plot_path)
    if img:
        parts.append(f'<img src="data:image/png;base64,{img}" alt="sweep">')
    return "".join(parts)


def _labels_section(labels) -> str:
    names = labels["names"]
    rows = []
    for q, (sh, ex) in enumerate(zip(labels["shares"], labels["explained"])):
        rows.append([f"{q + 1}"] + [f"{100 * v:.0f} %" for v in sh] + [f"{100 * max(ex, 0):.0f} %"])
    return ("<h2>Variants by manufacturing operation</h2><p>Share of each variant's deviation field "
            "explained by the bend, twist, stretch and punch patterns of the control net (least squares on "
            "the shape).</p>" + html_table(["variant"] + names + ["explained"], rows))


def write_sweep_report(path: Path, rows, plot_path) -> Path:
    path.write_text("<!DOCTYPE html><html><head><meta charset='utf-8'><title>PSE resolution sweep</title>"
                    f"<style>{STYLE}</style></head><body><h1>PSE Variation — resolution sweep</h1>"
                    f"{_sweep_section(rows, plot_path)}</body></html>", encoding="utf-8")
    return path


def _envelope_section(images, s) -> str:
    """The envelope images (paper Figs. 6 and 8), side by side."""
    cells = []
    F = (s.get("display") or {}).get("exaggeration", 1)
    for key, caption in (("envelope", "the part in its control net; each control point's sphere is its "
                                      "influence zone (size and colour: the radius, grey: frozen)"),
                         ("envelope_variant", f"variant {images.get('variant', '')} (largest ρ of the kept "
                                              f"variants): its control net displaced × {F:g} (orange) beside "
                                              "the nominal net (grey)")):
        img = img_file(images.get(key))
        if img:
            cells.append(f'<figure class="half"><img src="data:image/png;base64,{img}" alt="{key}">'
                         f'<figcaption class="small">{html.escape(caption)}</figcaption></figure>')
    return "<h3>Envelope</h3><div class='row'>" + "".join(cells) + "</div>" if cells else ""


def write_report(path: Path, summary: dict, bundle, images: dict, extras=None) -> Path:
    """Write report.html. ``images``: name -> PNG path (turntable, contact_sheet, risk_map);
    ``extras``: ``labels`` (operation shares of the variants), ``sweep`` rows and ``sweep_plot``."""
    extras = extras or {}
    s = summary
    parts = [f"<h1>PSE Variation — {html.escape(s.get('name', 'study'))}</h1>",
             f"<p>{html.escape(s.get('description') or '')}</p>"]
    img = img_file(images.get("turntable"))
    if img:
        parts.append(f'<img class="hero" src="data:image/png;base64,{img}" alt="a variant">')
    parts.append(_settings_section(s))
    parts += _yield_and_radii_sections(s, bundle)
    parts.append(_envelope_section(images, s))
    parts += _eta_and_risk_sections(s, bundle, images)
    contrib = s["contributors"]
    parts.append("<h2>Contributors</h2><p>Share of the deviation variance at the riskiest vertices.</p>")
    parts.append(html_table(["control point", "share of variance"], [
        (f"P<sub>{''.join(map(str, c['ijk']))}</sub>", f"{100 * c['share']:.1f} %") for c in contrib["ranking"]]))
    parts.append(_states_section(s, images))
    parts.append(_measures_section(s, bundle))
    img = img_file(images.get("contact_sheet"))
    if img:
        parts.append("<h2>Variants</h2>" + f'<img src="data:image/png;base64,{img}" alt="contact sheet">')
    if extras.get("labels"):
        parts.append(_labels_section(extras["labels"]))
    if extras.get("sweep"):
        parts.append(_sweep_section(extras["sweep"], extras.get("sweep_plot")))
    return write_page(path, "PSE Variation report", parts, s)


def write_page(path: Path, title: str, parts: list, s: dict) -> Path:
    """The report's page: its sections ``parts``, then the notes, whether plots are left out and the
    software that made it (from the summary ``s``)."""
    parts = list(parts)
    if s.get("messages"):
        parts.append("<h2>Notes</h2><ul>" + "".join(f"<li>{html.escape(m)}</li>" for m in s["messages"]) + "</ul>")
    if pyplot() is None:
        parts.append("<p><em>matplotlib is not available: plots are left out.</em></p>")
    sw = s["software"]
    parts.append(f"<p class='small'>PSE Variation {sw['pse_variation']}, Python {sw['python']}, numpy "
                 f"{sw['numpy']}, scipy {sw['scipy']}; total {s['timings_s']['total']:.1f} s.</p>")
    path.write_text(f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
                    f"<style>{STYLE}</style></head><body>{''.join(parts)}</body></html>", encoding="utf-8")
    return path


def _settings_section(s) -> str:
    z, st = s["zones"], s["settings"]
    tol = st["tolerance"]
    return "<h2>Settings</h2>" + html_table(["setting", "value"], [
        ("part", f"{s['part']['vertices']} vertices, {s['part']['faces']} faces, "
                 f"{' × '.join(f'{x:.1f}' for x in s['part']['size_mm'])} mm"),
        ("tolerance", f"{tol['lower']:g} mm ≤ d ≤ {tol['upper']:g} mm along the normal"),
        ("envelope", f"{' × '.join(map(str, s['envelope']['counts']))} {s['envelope']['basis']}, degrees "
                     f"{s['envelope']['degrees']}"),
        ("zones", f"{st['mode']}, {st['objective']}, η = {st['eta']:g} (per-point rate "
                  f"{100 * z['per_point_rate']:.3f} %)"),
        ("sampling", f"{st['sampling']} ({st['distribution']}{', truncated' if st['truncated'] else ''}), "
                     f"seed {st['seed']}, Q = {st['Q']}, K = {st['K']}"),
        ("target yield", "—" if st["target_yield"] is None else f"{st['target_yield']}"),
        ("reference", html.escape(s.get("reference", {}).get("description", "nominal (CAD frame)"))),
        ("display", f"deformation × {(s.get('display') or {}).get('exaggeration', 1):g} in every image "
                    "(display only: all figures are true, F = 1)"),
    ])


def _yield_and_radii_sections(s, bundle) -> list:
    """The part-level yield (and its calibration), the rho histogram and the radii table."""
    y, z = s["yield"], s["zones"]
    parts = []
    lo, hi = y["ci95"]
    parts.append(f"<h2>Part-level yield</h2><p class='big'>{100 * y['value']:.2f} % of variant parts "
                 f"conform everywhere (95 % CI {100 * lo:.2f} – {100 * hi:.2f} %, "
                 f"{y['conforming']} of {y['samples']})</p>")
    cal = s.get("calibration")
    if cal:
        c = cal["check"]
        parts.append(f"<p>Radii calibrated to a part-level yield of {cal['target_yield']}: factor "
                     f"{cal['factor']:.4f}; on a fresh, independent sample set the yield is "
                     f"{100 * c['yield']:.2f} % (95 % CI {100 * c['ci95'][0]:.2f} – {100 * c['ci95'][1]:.2f} %).</p>")
    hist = rho_histogram(bundle.rho)
    if hist:
        parts.append(f'<img src="data:image/png;base64,{hist}" alt="histogram of rho">')
    r = z["radius_mm"]
    parts.append(f"<h2>Influence radii (Table II layout)</h2><p>min {r['min']:.3f}, mean {r['mean']:.3f}, "
                 f"max {r['max']:.3f} mm; {z['capped']} capped at the maximum radius, {z['frozen']} frozen.</p>")
    parts.append(radii_table(tuple(int(c) for c in bundle.counts), bundle.radii, bundle.frozen))
    return parts


def _eta_and_risk_sections(s, bundle, images) -> list:
    """The eta table, the risk map and the statistics note."""
    parts = []
    parts.append("<h2>η table</h2><p>Per-point rate 2Φ(η) − 1 against the measured part-level yield "
                 "when every control point moves as N(0, (r/η)²).</p>")
    parts.append(html_table(["η", "per-point rate", "part-level yield (measured)", "95 % CI", "samples"], [
        (f"{row['eta']:g}", f"{100 * row['per_point_rate']:.4f} %", f"{100 * row['part_yield_measured']:.2f} %",
         f"{100 * row['part_yield_ci95'][0]:.2f} – {100 * row['part_yield_ci95'][1]:.2f} %", row["samples"])
        for row in s["eta_table"]]))
    img = img_file(images.get("risk_map"))
    parts.append("<h2>Risk map</h2>")
    risk = s["risk"]
    parts.append(f"<p>Largest exceedance probability {100 * (risk['max_exceed_prob'] or 0):.3f} %, "
                 f"{risk['vertices_at_risk']} vertices ever out of tolerance in the samples, smallest Cpk "
                 f"{(risk['min_cpk'] or 0):.2f}.</p>")
    parts.append(_statistics_note(s, bundle))
    if img:
        kind = images.get("risk_kind", "RISK")
        caption = ("exceedance probability, dark = never out, bright = most often out" if kind == "RISK" else
                   "no vertex ever left the tolerance: standard deviation / limit, bright = largest spread")
        parts.append(f'<img src="data:image/png;base64,{img}" alt="risk map"><p class="small">{caption}</p>')
    return parts
