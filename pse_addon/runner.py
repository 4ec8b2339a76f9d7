"""What the operators and the command line compute: read the part, run the
engine, write the scene.

Every step takes the study's :class:`core.StudyConfig` as a value (the
operators pass the part's stored configuration, the command line the preset
it parsed) and returns its results as values. Each first computes everything
(where bad input raises ``ValueError``) and only then touches the scene, so a
user error leaves the scene as it was.
"""

from __future__ import annotations

import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import bpy
import numpy as np

from .. import core
from . import names
from .properties import config_store, preferences
from .scene import ghost, heatmap, legend, made, markers, mesh, net, stash, store
from .scene import lattice as bridge_lattice
from .scene import variants as bridge_variants
from .scene import zones as bridge_zones


def _prepare(context, part, cfg, progress=None, allow_large=False):
    geo = mesh.read_part(part, context.evaluated_depsgraph_get(), context.scene)
    prep = core.study.preparation.prepare_study(cfg, geo.vertices, geo.faces, geo.groups, progress, allow_large=allow_large)
    return geo, prep


def create_envelope(context, part, cfg):
    """Build the lattice from the part and the envelope settings of ``cfg``."""
    geo, prep = _prepare(context, part, cfg)
    lattice = bridge_lattice.ensure_lattice(part, prep.envelope, geo.mm_per_unit)
    return lattice, prep.envelope, geo.notes + prep.messages


def compute_zones(context, part, cfg, progress=None, allow_large=False):
    """Influence radii: lattice, zone spheres, influence vertex groups."""
    geo = mesh.read_part(part, context.evaluated_depsgraph_get(), context.scene)
    computed = solve_zones(geo, cfg, progress, allow_large)
    return apply_zones(part, geo, computed)


def solve_zones(geo, cfg, progress=None, allow_large=False):
    """The zones of a read part (no bpy: safe in a worker thread). Returns (prep, zones, messages)."""
    prep = core.study.preparation.prepare_study(cfg, geo.vertices, geo.faces, geo.groups, progress, allow_large=allow_large)
    zones, messages = core.study.preparation.solve_study_zones(
        cfg, prep, progress=None if progress is None else (lambda text: progress("zones", 0.0, text)))
    return prep, zones, prep.messages + messages


def apply_zones(part, geo, computed):
    """Write computed zones into the scene (main thread). Returns (zones, notes)."""
    prep, zones, messages = computed
    env = prep.envelope
    bridge_lattice.ensure_lattice(part, env, geo.mm_per_unit)
    bridge_zones.write_zones(part, env.control_points(), zones.radii, zones.frozen, geo.mm_per_unit)
    notes = []
    _influence_groups(part, prep.W, env.counts, notes)
    store.save_zones(part, zones, env, geo.mm_per_unit, prep.reference)
    s = part.pse
    r = zones.radii[~zones.frozen]
    s.radius_min, s.radius_mean, s.radius_max = float(r.min()), float(r.mean()), float(r.max())
    s.has_zones = True
    return zones, geo.notes + messages + notes


class Cancelled(Exception):
    """The user cancelled a long job (Esc): raised from its progress callback, nothing is written."""


@dataclass
class StudyInputs:
    """What a study reads from the scene (main thread); the computation needs nothing else."""

    geo: object
    cfg: object
    mates: dict
    compliant: dict | None
    allow_large: bool
    threads: int | None = None      # the engine's BLAS threads (None: as configured)


def failed_runs_folder() -> Path:
    """Where the panel keeps a failed CalculiX run's decks and messages: a new folder in the system's
    temporary folder (its path is in the operator's report)."""
    return Path(tempfile.mkdtemp(prefix="pse_ccx_failed_"))


def study_inputs(context, part, cfg, allow_large=False, mates=None, compliant=None, threads=None) -> StudyInputs:
    """Read the part, its mating objects and the CalculiX preference (touches bpy: main thread)."""
    geo = mesh.read_part(part, context.evaluated_depsgraph_get(), context.scene)
    bridge_variants.check_shape_keys(part)
    mates = scene_mates(part, cfg, geo.mm_per_unit) if mates is None else mates
    threads = preferences_threads() if threads is None else (threads or None)
    if compliant is None and cfg.reference.mode == "restrained":
        compliant = {"ccx": preferences_ccx(), "failed": failed_runs_folder}
    if compliant is not None:
        compliant = dict(compliant, threads=compliant.get("threads") or threads)
    return StudyInputs(geo, cfg, mates, compliant, allow_large, threads)


def compute_study(inputs: StudyInputs, progress=None):
    """The study itself: numpy, scipy and CalculiX only, no bpy (safe in a worker thread). A progress
    callback that raises :class:`Cancelled` stops it; the scene is untouched either way."""
    g = inputs.geo
    with core.runtime.threads.limited(inputs.threads):
        result = core.run_study(inputs.cfg, g.vertices, g.faces, g.groups, progress=progress,
                                allow_large=inputs.allow_large, mates=inputs.mates, compliant=inputs.compliant)
    core.runtime.memory.release_free_memory()        # the Monte Carlo's freed tiles, before Blender's shape keys
    return result


def generate_variants(context, part, cfg, progress=None, allow_large=False, mates=None, compliant=None,
                      exaggerate="auto", threads=None):
    """The whole study: zones, Q analysed variants, K kept on the timeline, heat maps.

    Returns (core.StudyResult, notes). The part's stored configuration
    becomes ``cfg`` (what ran is what the panel then shows)."""
    inputs = study_inputs(context, part, cfg, allow_large, mates, compliant, threads)
    result = compute_study(inputs, progress)
    return apply_study(context, part, inputs, result, exaggerate)


def apply_study(context, part, inputs: StudyInputs, result, exaggerate="auto", release_weights=False):
    """Write a computed study into the scene (main thread). Returns (result, notes).

    ``release_weights``: drop the study's W (V x g float64, 0.2 GB at a million vertices, g = 24;
    ``result.weights`` becomes None) and write the shape keys from a float32 copy, so that W is not
    held beside the keys and the heat maps (the command line, which needs W no further). A
    restrained study keeps it: its bundle's restrained deviations are made from W."""
    geo, cfg = inputs.geo, inputs.cfg
    W = result.weights
    lim = result.limits
    # With the nominal reference (and no restrained state) the heat-map modifier computes each
    # variant's deviation from the shape on screen: only variant 1's ratios are stored (the placeholder).
    computed_display = result.reference.mode == "nominal" and result.reference.sensitivity is None
    # The heat map follows the study's reference (nominal, best fit, the locators or the restrained state).
    ratios, max_dev = variant_ratios(result.reference.deviations, W, result, every=not computed_display)
    restrained = free_ratios = None
    if result.reference.sensitivity is not None:
        restrained = _restrained_fields(result)
        free_ratios, _ = variant_ratios(_free_deviations, W, result)
    core.runtime.memory.release_free_memory()        # the deviation chunks, before the shape keys
    # Scene writes from here on.
    stash.remember(part, context.scene)
    config_store.store(part, cfg)
    mm = geo.mm_per_unit
    env = result.envelope
    lattice = bridge_lattice.ensure_lattice(part, env, mm)
    bridge_zones.write_zones(part, env.control_points(), result.radii, result.zones.frozen, mm)
    notes = []
    _influence_groups(part, W, env.counts, notes)
    if release_weights and result.reference.sensitivity is None:
        # The keys are float32: a float32 W gives them the same coordinates (its rounding, 6e-8 of a
        # move, lies far below a float32 coordinate's) in half the memory while they are written.
        W = W.astype(np.float32)
        result.weights = None
        core.runtime.memory.release_free_memory()
    bridge_variants.write_variants(part, lattice, env, W, result.displacements, mm, context.scene, restrained)
    del W
    core.runtime.memory.release_free_memory()        # the keys' offsets, before the heat maps
    _write_markers(part, cfg, result, mm)
    ghost.write_ghost(part, part.pse.show_ghost)
    mc = result.mc
    stats = dict(zip(names.STAT_ATTRIBUTES, (mc.dev_mean, mc.dev_std, mc.dev_min, mc.dev_max, mc.exceed_prob)))
    factor = exaggeration_for(result, max_dev, exaggerate)
    result.display = {"exaggeration": factor, "auto": exaggerate == "auto"}
    computed = None
    if result.reference.mode == "nominal":       # the deviation is a function of the shape on screen
        computed = {"normals": result.normals, "lower": lim.lower, "upper": lim.upper,
                    "required": lim.required, "mm_per_unit": mm}
    heatmap.write_heatmaps(part, ratios, mc.exceed_prob, mc.dev_std, result.limits.t, stats, free_ratios,
                           None if result.free_mc is None else result.free_mc.exceed_prob, factor, computed)
    part.pse["exaggeration"] = factor          # the panel field, without re-running its update
    net.write_nets(part, env, result.displacements, mm, factor)
    legend.store_info(part, legend.legend_info(result, factor))
    legend.refresh(part, "DEVIATION")
    if restrained is not None:
        bridge_variants.show_state(part, part.pse.timeline_state)
    store.save_results(part, result, mm)
    s = part.pse
    r = result.radii[~result.zones.frozen]
    s.radius_min, s.radius_mean, s.radius_max = float(r.min()), float(r.mean()), float(r.max())
    s.yield_value = mc.yield_
    s.yield_lo, s.yield_hi = mc.yield_ci()
    s.calibration_factor = result.calibration_factor
    s.has_zones = s.has_variants = True
    s.heatmap = "DEVIATION"
    _vertex_color_shading(context)
    core.runtime.memory.release_free_memory()        # the ghost's and the heat maps' transients
    return result, geo.notes + result.messages + notes


#: Weights (V x g) above which influence vertex groups are not written unless asked for: Blender has
#: no bulk write for vertex groups (about 0.2 us per weight: 5 s at a million vertices, g = 24).
INFLUENCE_GROUPS_MAX_WEIGHTS = 5_000_000


def influence_groups_wanted(part, shape, notes) -> bool:
    """Whether to write the influence vertex groups: as the part's setting says, except that the
    default is not applied above INFLUENCE_GROUPS_MAX_WEIGHTS (a note says so)."""
    s = part.pse
    if not s.influence_groups:
        return False
    V, g = shape
    if V * g > INFLUENCE_GROUPS_MAX_WEIGHTS and not s.is_property_set("influence_groups"):
        notes.append(f"influence vertex groups not written for {V} vertices x {g} control points (several "
                     "seconds); switch Influence Groups on in the Weights panel to write them")
        return False
    return True


def _influence_groups(part, W, counts, notes) -> None:
    """Write the influence vertex groups where wanted. Skipped for the part's size, ours of an
    earlier study are removed (they would hold another envelope's weights beside this study)."""
    before = len(notes)
    if influence_groups_wanted(part, W.shape, notes):
        mesh.write_influence_groups(part, W, counts)
    elif len(notes) > before:
        mesh.remove_influence_groups(part)


def _restrained_fields(result):
    """``fields(variants)``: the restrained displacement fields (k, V, 3) mm of the variants in the
    slice, for :func:`bridge_variants.write_variants` (a few at a time, never all K)."""
    def fields(variants):
        return result.reference.restrained_displacements(result.weights, result.displacements[variants])
    return fields


def _free_deviations(W, normals, vertices, displacements):
    """Deviations (V, k) of the free state (the nominal reference), for :func:`variant_ratios`."""
    return core.deviations(W, normals, displacements)


def variant_ratios(deviations, W, result, every=True):
    """Deviation / limit of the kept variants, float32 (V, K) (``every``) or (V, 1) for variant 1
    alone, and the largest |deviation| of all K (mm); computed a few variants at a time.

    ``deviations(W, normals, vertices, displacements (k, g, 3))`` gives (V, k) mm."""
    lim, D = result.limits, result.displacements
    V, K = len(result.vertices), len(D)
    out = np.zeros((V, K if every else min(K, 1)), dtype=np.float32)
    biggest = 0.0
    for sl in core.runtime.budget.variant_chunks(V, K):
        d = deviations(W, result.normals, result.vertices, D[sl])
        if d.size:
            biggest = max(biggest, float(np.max(np.abs(d))))
        r = heatmap.deviation_ratio(d, lim.lower, lim.upper, lim.required)
        take = slice(sl.start, min(sl.stop, out.shape[1]))
        if take.stop > take.start:
            out[:, take] = r[:, : take.stop - take.start]
    return out, biggest


def exaggeration_for(result, max_deviation, exaggerate="auto") -> float:
    """The display scale: a number as given, or ``"auto"`` (the largest deviation of the kept
    variants, ``max_deviation`` mm, about 2 % of the part's largest side, on a 1-2-5 step)."""
    if exaggerate != "auto":
        factor = float(exaggerate)
        if not np.isfinite(factor) or factor <= 0:
            raise ValueError(f"the exaggeration must be a number > 0 or 'auto', got {exaggerate!r}")
        return factor
    size = float(np.ptp(result.vertices, axis=0).max())
    return core.study.pipeline.auto_exaggeration(float(max_deviation), size)


def safe_normals(geo) -> np.ndarray:
    """Vertex normals (V, 3) of a read part; +z where a vertex has none (it is then not required)."""
    N = core.vertex_normals(geo.vertices, geo.faces)
    return np.where(np.linalg.norm(N, axis=1)[:, None] == 0, [0.0, 0.0, 1.0], N)


def study_reference(cfg, env, W, geo, normals, stored=None):
    """The deviation reference of the part's study, built from the scene; a restrained study's from
    the fixture and influence fields ``stored`` with its zones (:func:`store.load_results`), with no
    CalculiX run.

    Raises ValueError for a restrained study whose fields are not stored (or are of another mesh)."""
    if cfg.reference.mode == "restrained":
        fixture = (stored or {}).get("fixture")
        S = (stored or {}).get("fixture_sensitivity")
        if not fixture or S is None or S.shape[1] != len(geo.vertices):
            raise ValueError("this restrained study's fixture influence fields are not in the file (or the mesh "
                             "has changed since): compute the zones again")
        return core.reference.datums.restrained(env, fixture, S, normals)
    limits = core.study.preparation.resolve_limits(cfg, len(geo.vertices), geo.groups or {})
    return core.study.preparation.make_reference(cfg, env, W, geo.vertices, normals, limits.required, geo.groups or {},
                                     geo.faces)


def preferences_ccx():
    """The CalculiX executable set in the add-on's preferences (None: PSE_CCX, then the PATH)."""
    return getattr(preferences.get(), "ccx_path", "") or None


def preferences_threads():
    """The engine's threads set in the add-on's preferences (None: all cores)."""
    return getattr(preferences.get(), "threads", 0) or None


def preferences_exaggeration():
    """The display exaggeration of new studies from the preferences: a number, or ``"auto"``."""
    return getattr(preferences.get(), "exaggeration", 0.0) or "auto"


def scene_mates(part, cfg, mm_per_unit) -> dict:
    """Mating surfaces the measures name that are objects of the file: (vertices in the part's space, mm; faces)."""
    mates = {}
    for m in cfg.measures:
        name = m.get("mate")
        obj = bpy.data.objects.get(name) if name else None
        if obj is None or obj.type != "MESH" or name in mates:
            continue
        V, F = mesh.read_mesh_arrays(obj, 1.0)
        M = np.array(part.matrix_world.inverted() @ obj.matrix_world)
        mates[name] = ((V @ M[:3, :3].T + M[:3, 3]) * mm_per_unit, F)
    return mates


def _write_markers(part, cfg, result, mm) -> None:
    locs = [dict(loc, name=spec.get("name") or f"L{i + 1}")
            for i, (spec, loc) in enumerate(zip(cfg.reference.locators, result.reference.locators))]
    size = 0.04 * float(np.ptp(result.vertices, axis=0).max())
    markers.write_markers(part, locs, result.measures, mm, size)


def clear_results(part, scenes=None) -> None:
    """Remove everything a study put on the part and around it, and put back the
    scene settings it changed (frame range, colour type, active colour attribute). Shape keys the
    user made stay, whatever their names, and so do edits kept by Edit Control Net (Keep)."""
    made.remove_shape_keys(part, names.FIT_KEYS)
    bridge_variants.remove_variants(part)
    markers.remove_markers(part)
    ghost.remove_ghost(part)
    net.remove_nets(part)
    heatmap.remove_heatmaps(part)
    mesh.remove_influence_groups(part)
    bridge_zones.remove_zones(part)
    bridge_lattice.remove_lattice(part)
    if (obj := legend.find_legend()) is not None and obj.get(names.PART) == part.name:
        legend.remove_legend()
    for key in (names.RESULTS, names.LEGEND, names.FIXTURE_FIELDS):
        if key in part:
            del part[key]
    s = part.pse
    s.has_zones = s.has_variants = False
    s.yield_value = s.yield_lo = s.yield_hi = 0.0
    s.radius_min = s.radius_mean = s.radius_max = 0.0
    s.calibration_factor = 1.0
    stash.restore(part, bpy.data.scenes if scenes is None else scenes)


def _vertex_color_shading(context) -> None:
    """Show colour attributes in Workbench (renders, and 3D views when there is a screen)."""
    context.scene.display.shading.color_type = "VERTEX"
    screen = getattr(context, "screen", None)
    for area in (screen.areas if screen else []):
        if area.type == "VIEW_3D":
            for space in area.spaces:
                if space.type == "VIEW_3D" and space.shading.type == "SOLID":
                    space.shading.color_type = "VERTEX"


def log(message: str) -> None:
    if bpy.app.background:
        print(message, file=sys.stdout, flush=True)
