"""Validation steps on a part with computed zones (paper section VIII): fit a measured part to the
zones (its shape key and residual heat map), and generate the variants of one manufacturing
operation in place of the random ones. Like every step (:mod:`.runner`), each computes first and
writes the scene last.
"""

from __future__ import annotations

import numpy as np

from .. import core
from . import names
from .properties import config_store
from .scene import heatmap, made, mesh, stash, store
from .scene import lattice as bridge_lattice
from .scene import variants as bridge_variants


def stored_study(context, part):
    """Stored zones + the part's geometry: what fitting and operations need."""
    results = store.load_results(part)
    if results is None:
        raise ValueError(f"'{part.name}' has no zones yet: compute the zones (or generate variants) first")
    geo = mesh.read_part(part, context.evaluated_depsgraph_get(), context.scene)
    env = results["envelope"]
    W = env.weights(geo.vertices, outside="clamp")
    N = core.vertex_normals(geo.vertices, geo.faces)
    return results, geo, env, W, N


def measured_fit(context, part, measured_obj, noise_mm=0.01, register=False):
    """Fit the zones to a measured object: a PSE_fit shape key and a residual heat map."""
    if measured_obj is None or measured_obj.type != "MESH":
        raise ValueError("select the measured part (a mesh), then the part (active)")
    results, geo, env, W, N = stored_study(context, part)
    ev = measured_obj.evaluated_get(context.evaluated_depsgraph_get())
    me = ev.to_mesh()
    try:
        co = np.empty(len(me.vertices) * 3, dtype=np.float32)
        me.vertices.foreach_get("co", co)
        measured_faces = mesh.faces_of(me) if len(me.polygons) else None
    finally:
        ev.to_mesh_clear()
    if not len(co):
        raise ValueError(f"the measured object '{measured_obj.name}' is empty")
    # Into the part's own coordinates (mm): measured object space -> world -> part space.
    M = np.array(part.matrix_world.inverted() @ measured_obj.matrix_world)
    pts = co.reshape(-1, 3).astype(float) @ M[:3, :3].T + M[:3, 3]
    pts *= geo.mm_per_unit
    same = len(pts) == len(geo.vertices) and core.validation.fitting.same_faces(measured_faces, geo.faces)
    limits = core.study.preparation.resolve_limits(config_store.config_of(part), len(geo.vertices), geo.groups or {})
    limit = core.validation.fitting.tolerance_scale(limits.lower, limits.upper, limits.required)
    fit = core.fit_measured(env, geo.vertices, N, pts, results["radii"], weights=W,
                            variants=results.get("displacements"), noise_mm=noise_mm, faces=geo.faces,
                            correspondence="vertices" if same else "scan", register=register, limit_mm=limit)
    # Scene writes from here on.
    mm = geo.mm_per_unit
    bridge_variants.ensure_basis(part)
    key = part.data.shape_keys
    if not made.names_of(key, names.FIT_KEYS) and names.FIT_KEY in key.key_blocks \
            and names.FIT_RESIDUAL in part.data.attributes:
        made.remember(key, names.FIT_KEYS, names.FIT_KEY)   # a fit saved by a version that kept no record
    made.remove_shape_keys(part, names.FIT_KEYS)            # the last fit's key, never a key of the user's
    kb = made.add_shape_key(part, names.FIT_KEYS, names.FIT_KEY)
    key = part.data.shape_keys
    rest = np.empty(len(geo.vertices) * 3, dtype=np.float32)
    key.reference_key.points.foreach_get("co", rest)
    kb.points.foreach_set("co", (rest.reshape(-1, 3) + np.asarray(W @ fit.displacements) / mm).astype(np.float32).ravel())
    mesh.set_float_attribute(part.data, names.FIT_RESIDUAL, fit.residual)
    scale = max(float(np.max(np.abs(fit.residual))), 1e-12)
    from .scene import colormaps
    mesh.set_color_attribute(part.data, names.FIT_COLOR,
                                    colormaps.apply(colormaps.SEQUENTIAL, np.abs(fit.residual) / scale))
    return fit


def operation_variants(context, part, cfg, kind, count, axis=None, direction=None, to_limit=False):
    """Variants of one manufacturing operation on the timeline, in place of the random ones.

    Deviations are measured as ``cfg`` measures them (its limits and reference);
    amplitudes go up to the largest inside every zone, or with ``to_limit`` to
    where the part reaches its tolerance (rho = 1). Returns (amplitudes, rho per variant)."""
    results, geo, env, W, N = stored_study(context, part)
    ops = core.sampling.operations
    U = ops.pattern(env, kind, axis=axis, direction=direction, frozen=results["frozen"])
    lim = core.study.preparation.resolve_limits(cfg, len(N), geo.groups)
    ref = core.study.preparation.make_reference(cfg, env, W, geo.vertices, N, lim.required, geo.groups)
    d_unit = ref.deviations(W, N, geo.vertices, U[None])[:, 0]
    amplitude = ops.limit_amplitude(d_unit, lim.lower, lim.upper, lim.required) if to_limit else None
    D, amps = ops.operation_variants(U, results["radii"], count, amplitude)
    d = np.outer(d_unit, amps)
    ratios = heatmap.deviation_ratio(d, lim.lower, lim.upper, lim.required)
    # Scene writes from here on.
    stash.remember(part, context.scene)
    lattice = bridge_lattice.ensure_lattice(part, env, geo.mm_per_unit)
    bridge_variants.write_variants(part, lattice, env, W, D, geo.mm_per_unit, context.scene)
    stats = {}
    for name in names.STAT_ATTRIBUTES:      # keep the Monte Carlo statistics of the study
        values = mesh.get_float_attribute(part.data, name)
        if values is not None:
            stats[name] = values
    exceed = stats.get("PSE_exceed_prob", np.zeros(len(N)))
    std = stats.get("PSE_dev_std", np.zeros(len(N)))
    heatmap.write_heatmaps(part, ratios, exceed, std, lim.t, stats, exaggerate=part.pse.exaggeration)
    part.pse.has_variants = True
    return amps, np.abs(ratios).max(axis=0)
