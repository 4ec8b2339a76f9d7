"""The study pipeline (its result is :class:`core.study.result.StudyResult`, its bundle :mod:`core.study.bundle`).

``run_study(config, vertices, faces)`` checks the mesh, builds the envelope,
solves the influence zones, runs the Monte Carlo analysis (calibrating the
radii to a target part-level yield if asked, and checking the calibration on
a fresh sample set), and returns a :class:`StudyResult`. ``result.save(folder)``
writes ``study.npz``, ``summary.json`` and ``radii.csv`` atomically;
``load_study(folder)`` reads them back. Lengths are millimetres.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from .. import native
from ..analysis.exact import applies as exact_applies
from ..analysis.exact import binomial_check, gaussian_statistics
from ..analysis.monte_carlo import calibration_factor, clopper_pearson, monte_carlo, riskiest_vertices, variance_shares
from ..analysis.tiles import TilePlan
from ..envelope.volume import Envelope
from ..geometry.mesh import check_mesh, size_warning
from ..geometry.parts import BUILTIN_MATES
from ..native import loader as native_loader
from ..reference.calculix import Material, influence_coefficients, resolve_fixture
from ..reference.datums import Reference, resolve_points
from ..reference.datums import best_fit as best_fit_reference
from ..reference.datums import locators as locator_reference
from ..reference.datums import nominal as nominal_reference
from ..reference.datums import restrained as restrained_reference
from ..reference.measures import contributors as measure_contributors
from ..reference.measures import measure_statistics, resolve_measures
from ..runtime.budget import Estimate, estimate_study
from ..sampling.learned import LearnedSampler, load_model, outside_zones_share
from ..sampling.sampler import Sampler, correlation_matrix
from ..zones.radii import PSEWarning, eta_table, solve_radii
from ..zones.tolerance import Limits, Tolerance
from .bundle import StudyBundle, load_study
from .config import StudyConfig
from .result import StudyResult

__all__ = ["run_study", "prepare_study", "resolve_limits", "auto_exaggeration", "solve_study_zones", "PreparedStudy", "StudyResult", "StudyBundle",
           "load_study", "ETA_TABLE"]

#: Reliability coefficients listed in the eta table of every study.
ETA_TABLE = (1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 6.0)

#: Seed offsets of the independent sample sets (calibration check, eta table).
CHECK_SEED_OFFSET = 1_000_003
ETA_SEED_OFFSET = 2_000_003
OUTSIDE_SEED_OFFSET = 3_000_017


def run_study(config: StudyConfig, vertices, faces, groups=None, progress=None,
              allow_large: bool = False, mates=None, compliant=None) -> StudyResult:
    """Run a whole study on a mesh.

    Parameters
    ----------
    config : StudyConfig
    vertices : array_like, shape (V, 3)
        Nominal part, mm, in the part's own coordinate system.
    faces : array_like (F, k) or sequence of polygons
        Faces (consistently wound: normals follow the winding).
    groups : dict of str -> bool mask (V,), optional
        Named vertex groups for tolerance regions and exclusions.
    progress : callable(phase: str, fraction: float, detail: str | None = None), optional
        Called as each long phase advances (``detail`` names the step, e.g.
        the zone solver's round).
    allow_large : bool
        Run a study above the size limits of :mod:`core.runtime.budget`.
    mates : dict of str -> (vertices (n, 3), faces), optional
        Mating surfaces of gap measures, by the name their ``mate`` gives
        (built-in ones such as ``builtin:hinge_mate`` need not be given).
    compliant : dict, optional
        Options of the restrained analysis (``reference.mode = "restrained"``):
        ``ccx`` (the CalculiX executable), ``keep`` (a folder for its deck and
        messages), ``deck_material`` (thickness, E, nu read from a CAE deck).

    Returns
    -------
    StudyResult

    Raises
    ------
    ValueError
        Bad mesh (empty, NaN, no faces, vertices without a normal), unknown
        groups, bad settings (also an unknown ``PSE_NATIVE``), or a study above
        the size limits.
    """
    native_loader.setting()                  # an unknown PSE_NATIVE is refused before any work
    report = progress or (lambda phase, fraction, detail=None: None)
    timings = {}
    t_all = time.perf_counter()
    prep = prepare_study(config, vertices, faces, groups, report, timings, allow_large=allow_large, mates=mates,
                         compliant=compliant)
    messages = list(prep.messages)
    V, env, W, limits, normals_safe = prep.vertices, prep.envelope, prep.W, prep.limits, prep.normals_safe

    t0 = time.perf_counter()
    report("zones", 0.0, prep.estimate.describe() if prep.estimate else None)
    zones, zone_messages = solve_study_zones(config, prep, progress=lambda text: report("zones", 0.0, text))
    messages += zone_messages
    z = config.zones
    radii = zones.radii.copy()
    timings["zones"] = time.perf_counter() - t0

    s = config.sampling
    corr = correlation_matrix(env.control_points(), s.correlation_length)
    correlation_factor = 1.0
    if corr is not None and z.mode == "statistical":
        # Correlated moves add up: the zones above solve the correlated per-point condition;
        # report how much smaller they are than independent ones (geometric mean ratio).
        independent, _ = solve_study_zones(config, prep, correlation=False)
        free = ~zones.frozen
        correlation_factor = float(np.exp(np.mean(np.log(radii[free] / independent.radii[free]))))
        messages.append(f"spatial correlation ({s.correlation_length:g} mm): statistical radii solved for "
                        f"correlated moves, {correlation_factor:.3f} x the independent ones (geometric mean)")

    learned = model = None
    if s.method == "learned":           # variants from a batch's distribution (core.sampling.learned)
        model = load_model(_beside(config, s.model), env.g)

    def sampler(r, seed):
        if model is not None:
            return LearnedSampler(model, seed)
        return Sampler(r, eta=z.eta, method=s.method, distribution=s.distribution,
                       truncate=config.truncate, seed=seed, correlation=corr)

    if model is not None:
        share = outside_zones_share(LearnedSampler(model, s.seed + OUTSIDE_SEED_OFFSET), radii)
        learned = {"model": str(s.model), "parts": model.parts, "modes": int(len(model.explained)),
                   "explained": [float(e) for e in model.explained], "outside_zones_share": share}
        if share > 0:
            messages.append(f"design warning: {100 * share:.1f} % of the learned distribution's variants move a "
                            "control point beyond its zone (the measured process varies more than the zones allow)")

    ref = prep.reference
    sched = config.compute.scheduler
    m_rows = np.array([m.signed_rows for m in prep.measures]) if prep.measures else None

    # One set of deviation blocks for every analysis measured with the study's reference.
    plan = TilePlan(W, normals_safe, limits, ref, V)

    def run(r, seed, keep, phase):
        return monte_carlo(W, normals_safe, limits, sampler(r, seed), s.samples, keep=keep,
                           chunk=s.chunk, progress=lambda f: report(phase, f), reference=ref, points=V,
                           measure_rows=m_rows, scheduler=sched, plan=plan)

    t0 = time.perf_counter()
    mc = run(radii, s.seed, s.variants, "monte carlo")
    timings["monte_carlo"] = time.perf_counter() - t0
    radii_uncal = radii.copy()
    factor = 1.0
    check = None
    if s.target_yield is not None:
        t0 = time.perf_counter()
        # Slightly inside 1 / rho_(k) so float32 rounding cannot push that sample out.
        factor = calibration_factor(mc.rho, s.target_yield) * (1 - 1e-6)
        radii = radii_uncal * factor
        mc = run(radii, s.seed, s.variants, "calibration")
        fresh = run(radii, s.seed + CHECK_SEED_OFFSET, 0, "check")
        lo, hi = fresh.yield_ci()
        check = {"yield": fresh.yield_, "ci95": [lo, hi], "samples": int(fresh.n_samples),
                 "seed": s.seed + CHECK_SEED_OFFSET,
                 "target_inside_ci": bool(lo <= s.target_yield <= hi)}
        timings["calibration"] = time.perf_counter() - t0
        if check["yield"] < s.target_yield and not check["target_inside_ci"]:
            messages.append(f"calibration check: yield {check['yield']:.5f} on a fresh sample set is below "
                            f"the target {s.target_yield}; use more samples")

    free = None
    if not ref.is_nominal and config.reference.mode == "restrained":
        t0 = time.perf_counter()
        free = monte_carlo(W, normals_safe, limits, sampler(radii, s.seed), s.samples, chunk=s.chunk,
                           progress=lambda f: report("free state", f), scheduler=sched)
        timings["free_state"] = time.perf_counter() - t0
    final_sampler = sampler(radii, s.seed)
    if exact_applies(final_sampler):
        ex = gaussian_statistics(W, normals_safe, V, limits, final_sampler.sigma,
                                 final_sampler.effective_correlation, ref)
        mc.use_exact(ex, binomial_check(ex["exceed_prob"], mc.exceed_prob, mc.n_samples))

    t0 = time.perf_counter()
    report("eta table", 0.0)
    eta_q = eta_samples(s.samples, len(V) * env.g)
    if eta_q < min(s.samples, ETA_SAMPLES) and not _eta_own(config):
        messages.append(f"eta table: {eta_q} independent samples (a tenth of Q for a part of {len(V)} vertices x "
                        f"{env.g} control points, to keep its cost near 10 % of the study); its part yields "
                        "carry correspondingly wider intervals")
    eta_rows = _eta_rows(config, mc, eta_q, lambda q: monte_carlo(
        W, normals_safe, limits, Sampler(radii, eta=1.0, method="sobol" if s.method == "sobol" else "gaussian",
                                         distribution="gaussian",
                                         truncate=False, seed=s.seed + ETA_SEED_OFFSET, correlation=corr),
        q, chunk=s.chunk, reference=ref, points=V, scheduler=sched, plan=plan).rho)
    contributors = _contributors(env, W, normals_safe, mc, limits, ref, V)
    measures = _measure_summary(prep, mc, radii)
    timings["eta_table_contributors"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_all
    return StudyResult(config, V, prep.faces, prep.normals, limits, env, zones, radii, radii_uncal, factor,
                       correlation_factor, mc, check, eta_rows, contributors, timings, messages,
                       prep.mesh_problems, W, prep.t_joint_edges, ref, prep.measures, measures, free,
                       learned=learned)


@dataclass
class PreparedStudy:
    """A checked mesh with its normals, limits, envelope and weights."""

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    normals_safe: np.ndarray
    limits: Limits
    envelope: Envelope
    W: object
    messages: list
    mesh_problems: list
    t_joint_edges: int = 0
    estimate: Estimate | None = None
    reference: Reference = field(default_factory=nominal_reference)
    measures: list = field(default_factory=list)


def study_material(config: StudyConfig, deck_material=None) -> Material:
    """The shell material: the preset's ``[material]``, else the deck's, else 1 mm steel."""
    deck = deck_material or {}
    default = Material()
    values = {}
    for k in ("thickness", "E", "nu"):
        v = getattr(config.material, k)
        values[k] = float(v if v is not None else deck.get(k, getattr(default, k)))
    return Material(**values)


def make_reference(config: StudyConfig, envelope, W, vertices, normals, required, groups, faces=None,
                   compliant=None) -> Reference:
    """The study's deviation reference (``[reference]``), built once.

    ``compliant``: options of the restrained analysis — ``ccx`` (path), ``keep``
    (folder for the deck and ccx's messages), ``deck_material``, ``progress``, ``threads``."""
    r = config.reference
    if r.mode == "restrained":
        opts = compliant or {}
        fixture = resolve_fixture(config.fixture.points, vertices, normals, groups, faces)
        material = study_material(config, opts.get("deck_material"))
        S, info = influence_coefficients(vertices, faces, material, fixture, ccx=opts.get("ccx"),
                                         keep=opts.get("keep"), progress=opts.get("progress"),
                                         threads=opts.get("threads"))
        far = [f for f in fixture if f["snap_mm"] > 1.0]
        notes = [f"CalculiX: {info['load_cases']} fixture load cases on {info['nodes']} nodes in "
                 f"{info['seconds']:.1f} s (t = {material.thickness:g} mm, E = {material.E:g} MPa, "
                 f"nu = {material.nu:g})"]
        if far:
            notes.append(f"{len(far)} fixture points snapped more than 1 mm to the nearest vertex (largest "
                         f"{max(f['snap_mm'] for f in far):.2f} mm)")
        ref = restrained_reference(envelope, fixture, S, normals, notes)
        ref.material, ref.ccx = material, info
        return ref
    if r.mode == "best_fit":
        return best_fit_reference(W, normals, vertices, required)
    if r.mode == "locators":
        locs = resolve_points(r.locators, vertices, normals, groups, what="locator")
        return locator_reference(envelope, locs)
    return nominal_reference()


def load_mates(config: StudyConfig, given=None) -> dict:
    """Mating surfaces of the measures: those given (name -> (vertices, faces)) and the built-in ones."""
    mates = dict(given or {})
    for m in config.measures:
        name = m.get("mate")
        if name and name not in mates and name in BUILTIN_MATES:
            part = BUILTIN_MATES[name]()
            mates[name] = (part.vertices, part.faces)
    return mates


def prepare_study(config: StudyConfig, vertices, faces, groups=None, progress=None, timings=None,
                  allow_large: bool = False, mates=None, compliant=None) -> PreparedStudy:
    """Check the mesh and build normals, limits, envelope and weights (the first
    phases of :func:`run_study`; the Blender extension also uses them alone).

    Before the weights are built, the cost of the weights and zones is
    estimated (:func:`core.runtime.budget.estimate_study`); above the documented
    limits a ``ValueError`` gives the estimate unless ``allow_large``."""
    config.validate()
    report = progress or (lambda phase, fraction, detail=None: None)
    timings = {} if timings is None else timings
    messages = [why] if (why := native.problem()) else []
    t0 = time.perf_counter()
    report("mesh", 0.0)
    V = np.asarray(vertices, dtype=float)
    mesh_report = check_mesh(V, faces)
    t_joints = mesh_report.orientation.non_manifold_edges
    if t_joints:
        # T-joints of welded or flanged decks: every face keeps its own side (its winding).
        messages.append(f"{t_joints} edges are shared by three or more faces (T-joints, e.g. a flange "
                        "meeting a web); normals there come from each face's own side")
    size_note = size_warning(V)
    if size_note:
        messages.append(size_note)
    if mesh_report.orientation.inconsistent_edges:
        o = mesh_report.orientation
        messages.append(f"inconsistent face winding: {o.flipped_faces} faces ({100 * o.flipped_share:.1f}%) "
                        "disagree with their neighbours; deviations there use flipped normals")
    normals = mesh_report.normals
    limits = resolve_limits(config, len(V), groups or {})
    zero = np.linalg.norm(normals, axis=1) == 0
    if np.any(zero & limits.required):
        raise ValueError(f"{int((zero & limits.required).sum())} vertices have no normal (unused by any face, "
                         "or only in degenerate faces); remove them or exclude them from the tolerance")
    faces_arr = np.asarray(faces) if isinstance(faces, np.ndarray) else _faces_array(faces)
    normals_safe = np.where(zero[:, None], [0.0, 0.0, 1.0], normals)
    timings["mesh"] = time.perf_counter() - t0

    e = config.envelope
    z = config.zones
    estimate = estimate_study(len(V), e.counts, z.mode, z.sample_points,
                              correlated=config.sampling.correlation_length > 0)
    over = estimate.over_limit()
    if over and not allow_large:
        raise ValueError(f"this study is too large to run by default ({', '.join(over)}): "
                         f"{estimate.describe()}; use fewer control points or sample_points, "
                         "or allow large studies (--allow-large)")
    t0 = time.perf_counter()
    report("envelope", 0.0)
    env = Envelope.around(V, counts=tuple(e.counts), basis=e.basis,
                          degree=tuple(e.degree) if isinstance(e.degree, list) else e.degree,
                          knots=e.knots, weights=e.weights, frame=e.frame, padding=e.padding)
    W = env.weights(V)
    timings["envelope"] = time.perf_counter() - t0
    report("fixture" if config.reference.mode == "restrained" else "envelope", 0.0)
    reference = make_reference(config, env, W, V, normals_safe, limits.required, groups or {}, faces_arr,
                               dict(compliant or {}, progress=lambda text: report("fixture", 0.0, text)))
    messages += reference.notes
    measures = resolve_measures(config.measures, V, normals_safe, groups or {}, env, reference,
                                load_mates(config, mates))
    return PreparedStudy(V, faces_arr, normals, normals_safe, limits, env, W, messages, mesh_report.problems(),
                         t_joints, estimate, reference, measures)


def solve_study_zones(config: StudyConfig, prep: PreparedStudy, correlation: bool = True, progress=None):
    """Influence radii for a prepared study. Returns (RadiiResult, messages).

    With ``correlation`` (default) a spatial correlation of the sampling is
    accounted for in statistical mode. ``progress(detail: str)`` is called
    as the solver advances (every round and Newton step)."""
    z = config.zones
    corr = correlation_matrix(prep.envelope.control_points(), config.sampling.correlation_length) \
        if correlation else None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PSEWarning)
        zones = solve_radii(prep.envelope, prep.vertices, prep.normals_safe, prep.limits,
                            mode=z.mode, eta=z.eta, objective=z.objective,
                            frozen=_frozen_spec(z.frozen), max_radius=z.max_radius or None,
                            sample_points=z.sample_points, weights=prep.W, correlation=corr,
                            progress=progress, reference=prep.reference)
    messages = [str(w.message) for w in caught]
    messages += [m for m in zones.messages if m not in messages]
    return zones, messages


# ---------------------------------------------------------------- pieces
def _beside(config: StudyConfig, name):
    """A file a preset names, relative to the preset's folder (the working folder without one)."""
    from pathlib import Path
    path = Path(name)
    return path if path.is_absolute() else (Path(config.source).parent if config.source else Path.cwd()) / path


def resolve_limits(config: StudyConfig, n: int, groups: dict) -> Limits:
    """The study's deviation limits on ``n`` vertices: the default, the regions, the exclusions."""
    spec = config.tolerance_spec()
    tol = Tolerance(spec["lower"], spec["upper"])
    for reg in config.tolerance.regions:
        mask = _group(groups, reg["group"], n)
        if "limit" in reg:
            tol = tol.with_region(mask, limit=reg["limit"])
        elif "profile" in reg:
            tol = tol.with_region(mask, limit=0.5 * reg["profile"])
        else:
            tol = tol.with_region(mask, lower=reg["lower"], upper=reg["upper"])
    for name in config.tolerance.exclude:
        tol = tol.excluding(_group(groups, name, n))
    return tol.resolve(n)


def _group(groups, name, n):
    if name not in groups:
        have = ", ".join(sorted(groups)) or "none"
        raise ValueError(f"unknown vertex group '{name}' in the tolerance settings; the part has: {have}")
    mask = np.asarray(groups[name], dtype=bool)
    if mask.shape != (n,):
        raise ValueError(f"vertex group '{name}' has {mask.size} entries for {n} vertices")
    return mask


def _frozen_spec(frozen):
    return [tuple(f) if isinstance(f, list) else f for f in frozen] or None


#: Samples of the eta table's own set (when the study's samples cannot be rescaled).
ETA_SAMPLES = 4000
#: Above this many weights (V x g) the eta table's set is a tenth of Q (at least 1000).
ETA_LARGE_WEIGHTS = 5_000_000


def eta_samples(samples: int, weights: int) -> int:
    """Size of the eta table's independent sample set for Q = ``samples`` and V x g = ``weights``."""
    q = min(int(samples), ETA_SAMPLES)
    if weights > ETA_LARGE_WEIGHTS:
        q = min(q, max(1000, int(samples) // 10))
    return q


def _eta_own(config) -> bool:
    """Whether the study's own samples, rescaled, give the eta table (statistical, untruncated Gaussian)."""
    s = config.sampling
    return (config.zones.mode == "statistical" and not config.truncate
            and (s.distribution in (None, "gaussian")) and s.method != "uniform")


def _eta_rows(config, mc, samples, unit_rho_fn):
    """eta table: per-point rate and measured part-level yield for sigma = r / eta.

    The part-level yield at eta' comes from untruncated Gaussian samples at
    sigma = r (eta = 1): rho scales as 1 / eta'. In a statistical, untruncated
    study these are the study's own samples rescaled; otherwise an extra
    independent set of ``samples`` (:func:`eta_samples`).
    """
    table = eta_table(ETA_TABLE)
    own = _eta_own(config)
    rho_unit = mc.rho * config.zones.eta if own else unit_rho_fn(samples)
    rows = []
    for eta, rate, ppm in zip(table["eta"], table["per_point_rate"], table["per_point_ppm_out"]):
        k = int(np.sum(rho_unit / eta <= 1.0))
        lo, hi = clopper_pearson(k, len(rho_unit))
        rows.append({"eta": eta, "per_point_rate": rate, "per_point_ppm_out": ppm,
                     "part_yield_measured": k / len(rho_unit), "part_yield_ci95": [lo, hi],
                     "samples": int(len(rho_unit)),
                     "source": "study samples" if own else "independent untruncated Gaussian samples"})
    return rows


def auto_exaggeration(max_deviation_mm: float, size_mm: float, share: float = 0.02) -> float:
    """Display scale F at which the largest deviation shows as about ``share`` of the part's size,
    rounded down to a 1-2-5 step (at least 1)."""
    if not max_deviation_mm > 0:
        return 1.0
    raw = share * size_mm / max_deviation_mm
    if raw <= 1:
        return 1.0
    exp = np.floor(np.log10(raw))
    for step in (5.0, 2.0, 1.0):
        if step * 10**exp <= raw * (1 + 1e-12):
            return float(step * 10**exp)
    return float(10**exp)


def _measure_summary(prep, mc, radii) -> dict:
    """Per measure: its statistics, where it is, and its contributors."""
    if not prep.measures:
        return {}
    from ..sampling import operations as ops
    patterns = {}
    for k in ops.PATTERNS:
        try:
            patterns[k] = ops.pattern(prep.envelope, k, frozen=radii <= 0)
        except ValueError:
            continue
    out = {}
    for i, m in enumerate(prep.measures):
        stats = measure_statistics(m.nominal + mc.measure_values[:, i], m.lsl, m.usl, m.nominal)
        out[m.name] = {"kind": m.kind, "point_mm": m.point.tolist(), "direction": m.direction.tolist(),
                       "vertex": m.vertex, "snap_mm": m.snap_mm, "mate": m.mate, **stats,
                       "contributors": measure_contributors(m, mc.cov_x, prep.envelope, patterns, radii)}
    return out


def _contributors(env, W, normals, mc, limits, reference=None, points=None, count=10, top=5):
    """Control points ranked by their share of the variance at the riskiest vertices."""
    idx = riskiest_vertices(mc, limits, count)
    shares = variance_shares(W, normals, mc.cov_x, idx, reference, points)
    mean_share = shares.mean(axis=0)
    order = np.argsort(-mean_share)[:top]
    ranking = [{"J": int(J), "ijk": [int(a) for a in env.ijk(J)], "share": float(mean_share[J])}
               for J in order]
    per_vertex = []
    for v, row in zip(idx, shares):
        best = np.argsort(-row)[:top]
        per_vertex.append({"vertex": int(v), "exceed_prob": float(mc.exceed_prob[v]),
                           "dev_std_mm": float(mc.dev_std[v]),
                           "top": [{"J": int(J), "ijk": [int(a) for a in env.ijk(J)], "share": float(row[J])}
                                   for J in best]})
    return {"riskiest_vertices": [int(v) for v in idx], "ranking": ranking, "per_vertex": per_vertex}


def _faces_array(faces):
    faces = list(faces)
    sizes = {len(f) for f in faces}
    if len(sizes) == 1:
        return np.asarray(faces, dtype=np.int64)
    k = max(sizes)  # ragged polygons: pad with -1
    out = np.full((len(faces), k), -1, dtype=np.int64)
    for i, f in enumerate(faces):
        out[i, : len(f)] = f
    return out
