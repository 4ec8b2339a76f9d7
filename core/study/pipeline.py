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
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..analysis.exact import applies as exact_applies
from ..analysis.exact import binomial_check, gaussian_statistics
from ..analysis.monte_carlo import (
    MonteCarloResult,
    calibration_factor,
    clopper_pearson,
    monte_carlo,
    riskiest_vertices,
    variance_shares,
)
from ..analysis.tiles import TilePlan
from ..native import loader as native_loader
from ..reference.measures import contributors as measure_contributors
from ..reference.measures import measure_statistics
from ..sampling.learned import LearnedSampler, load_model, outside_zones_share
from ..sampling.sampler import Sampler, correlation_matrix
from ..zones.radii import RadiiResult, eta_table
from .bundle import StudyBundle, load_study
from .config import StudyConfig
from .preparation import PreparedStudy, beside_preset, prepare_study, resolve_limits, solve_study_zones
from .result import StudyResult

__all__ = ["run_study", "auto_exaggeration", "eta_samples", "StudyResult", "StudyBundle", "load_study", "ETA_TABLE",
           "prepare_study", "resolve_limits", "solve_study_zones", "PreparedStudy"]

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
        the zone solver's round); with the phase ``"note"``, ``detail`` is a note
        of the study (also in ``StudyResult.messages``) as it arises.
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
    tell = _teller(messages, report)
    tell()
    zones = _zones_stage(config, prep, report, timings, messages)
    tell()
    sampling = _sampling_stage(config, prep, zones, messages)
    tell()
    run = _monte_carlo_runner(config, prep, sampling, report)
    t0 = time.perf_counter()
    mc = run(zones.radii, config.sampling.seed, config.sampling.variants, "monte carlo")
    timings["monte_carlo"] = time.perf_counter() - t0
    cal = _calibration_stage(config, run, mc, zones.radii, timings, messages)
    tell()
    free = _free_state_stage(config, prep, sampling, cal.radii, report, timings)
    _exact_statistics(prep, cal.mc, sampling.sampler(cal.radii, config.sampling.seed))
    t0 = time.perf_counter()
    eta_rows = _eta_stage(config, prep, cal, sampling, run, report, messages)
    contributors = _contributors(prep.envelope, prep.W, prep.normals_safe, cal.mc, prep.limits, prep.reference,
                                 prep.vertices)
    measures = _measure_summary(prep, cal.mc, cal.radii)
    timings["eta_table_contributors"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_all
    tell()
    return StudyResult(
        config=config, vertices=prep.vertices, faces=prep.faces, normals=prep.normals, limits=prep.limits,
        envelope=prep.envelope, zones=zones.result, radii=cal.radii, radii_uncalibrated=cal.radii_uncalibrated,
        calibration_factor=cal.factor, correlation_factor=zones.correlation_factor, mc=cal.mc, check=cal.check,
        eta_rows=eta_rows, contributors=contributors, timings=timings, messages=messages,
        mesh_problems=prep.mesh_problems, weights=prep.W, t_joint_edges=prep.t_joint_edges,
        reference=prep.reference, measures=prep.measures, measure_summary=measures, free_mc=free,
        learned=sampling.learned)


def _teller(messages, report):
    """``tell()``: hand the messages added since the last call to ``report`` as notes (phase
    ``"note"``), so that they are shown beside the phase they arose in."""
    told = [0]

    def tell():
        for m in messages[told[0]:]:
            report("note", 0.0, m)
        told[0] = len(messages)
    return tell


@dataclass
class ZoneStage:
    """The influence zones of a study, before any calibration."""

    result: RadiiResult
    radii: np.ndarray               # (g,) mm
    correlation: np.ndarray | None  # (g, g) of the sampling, or None
    correlation_factor: float       # correlated over independent statistical radii (geometric mean)


def _zones_stage(config, prep, report, timings, messages) -> ZoneStage:
    """The zones of the prepared study, and how a spatial correlation shrank them."""
    t0 = time.perf_counter()
    report("zones", 0.0, prep.estimate.describe() if prep.estimate else None)
    zones, zone_messages = solve_study_zones(config, prep, progress=lambda text: report("zones", 0.0, text))
    messages += zone_messages
    radii = zones.radii.copy()
    timings["zones"] = time.perf_counter() - t0
    s = config.sampling
    corr = correlation_matrix(prep.envelope.control_points(), s.correlation_length)
    factor = 1.0
    if corr is not None and config.zones.mode == "statistical":
        # Correlated moves add up: the zones above solve the correlated per-point condition;
        # report how much smaller they are than independent ones (geometric mean ratio).
        independent, _ = solve_study_zones(config, prep, correlation=False)
        free = ~zones.frozen
        factor = float(np.exp(np.mean(np.log(radii[free] / independent.radii[free]))))
        messages.append(f"spatial correlation ({s.correlation_length:g} mm): statistical radii solved for "
                        f"correlated moves, {factor:.3f} x the independent ones (geometric mean)")
    return ZoneStage(zones, radii, corr, factor)


@dataclass
class SamplingStage:
    """How the study draws its control moves: ``sampler(radii, seed)``, and the learned model's record."""

    sampler: Callable
    correlation: np.ndarray | None
    learned: dict | None


def _sampling_stage(config, prep, zones: ZoneStage, messages) -> SamplingStage:
    """The study's sampler (pseudo-random, Sobol or learned from measured parts)."""
    s, z = config.sampling, config.zones
    model = learned = None
    if s.method == "learned":           # variants from a batch's distribution (core.sampling.learned)
        model = load_model(beside_preset(config, s.model), prep.envelope.g)
    corr = zones.correlation

    def sampler(r, seed):
        if model is not None:
            return LearnedSampler(model, seed)
        return Sampler(r, eta=z.eta, method=s.method, distribution=s.distribution,
                       truncate=config.truncate, seed=seed, correlation=corr)

    if model is not None:
        share = outside_zones_share(LearnedSampler(model, s.seed + OUTSIDE_SEED_OFFSET), zones.radii)
        learned = {"model": str(s.model), "parts": model.parts, "modes": int(len(model.explained)),
                   "explained": [float(e) for e in model.explained], "outside_zones_share": share}
        if share > 0:
            messages.append(f"design warning: {100 * share:.1f} % of the learned distribution's variants move a "
                            "control point beyond its zone (the measured process varies more than the zones allow)")
    return SamplingStage(sampler, corr, learned)


def _monte_carlo_runner(config, prep, sampling: SamplingStage, report):
    """``run(radii, seed, keep, phase)``: a Monte Carlo measured with the study's reference, over one
    set of deviation blocks shared by every analysis of the study."""
    s = config.sampling
    m_rows = np.array([m.signed_rows for m in prep.measures]) if prep.measures else None
    plan = TilePlan(prep.W, prep.normals_safe, prep.limits, prep.reference, prep.vertices)

    def run(r, seed, keep, phase, sampler=None, samples=None):
        return monte_carlo(prep.W, prep.normals_safe, prep.limits, sampler or sampling.sampler(r, seed),
                           samples or s.samples, keep=keep, chunk=s.chunk,
                           progress=None if phase is None else (lambda f: report(phase, f)),
                           reference=prep.reference, points=prep.vertices, measure_rows=None if phase is None
                           else m_rows, scheduler=config.compute.scheduler, plan=plan)

    return run


@dataclass
class CalibrationStage:
    """The Monte Carlo of the final radii, and the calibration that scaled them (if any)."""

    mc: MonteCarloResult
    radii: np.ndarray               # (g,) mm, calibrated
    radii_uncalibrated: np.ndarray  # (g,) mm
    factor: float                   # radii / radii_uncalibrated
    check: dict | None              # the fresh sample set's yield and interval


def _calibration_stage(config, run, mc, radii, timings, messages) -> CalibrationStage:
    """Radii scaled to the target part-level yield, their Monte Carlo, and a fresh set's check."""
    s = config.sampling
    radii_uncal = radii.copy()
    if s.target_yield is None:
        return CalibrationStage(mc, radii, radii_uncal, 1.0, None)
    t0 = time.perf_counter()
    # Slightly inside 1 / rho_(k) so float32 rounding cannot push that sample out.
    factor = calibration_factor(mc.rho, s.target_yield) * (1 - 1e-6)
    radii = radii_uncal * factor
    mc = run(radii, s.seed, s.variants, "calibration")
    fresh = run(radii, s.seed + CHECK_SEED_OFFSET, 0, "check")
    lo, hi = fresh.yield_ci()
    check = {"yield": fresh.yield_, "ci95": [lo, hi], "samples": int(fresh.n_samples),
             "seed": s.seed + CHECK_SEED_OFFSET, "target_inside_ci": bool(lo <= s.target_yield <= hi)}
    timings["calibration"] = time.perf_counter() - t0
    if check["yield"] < s.target_yield and not check["target_inside_ci"]:
        messages.append(f"calibration check: yield {check['yield']:.5f} on a fresh sample set is below "
                        f"the target {s.target_yield}; use more samples")
    return CalibrationStage(mc, radii, radii_uncal, factor, check)


def _free_state_stage(config, prep, sampling: SamplingStage, radii, report, timings):
    """A restrained study's free state (the nominal reference), beside it; else None."""
    if prep.reference.is_nominal or config.reference.mode != "restrained":
        return None
    s = config.sampling
    t0 = time.perf_counter()
    free = monte_carlo(prep.W, prep.normals_safe, prep.limits, sampling.sampler(radii, s.seed), s.samples,
                       chunk=s.chunk, progress=lambda f: report("free state", f), scheduler=config.compute.scheduler)
    timings["free_state"] = time.perf_counter() - t0
    return free


def _exact_statistics(prep, mc, final_sampler) -> None:
    """Closed-form per-vertex statistics in place of the sampled ones, where the sampling allows."""
    if exact_applies(final_sampler):
        ex = gaussian_statistics(prep.W, prep.normals_safe, prep.vertices, prep.limits, final_sampler.sigma,
                                 final_sampler.effective_correlation, prep.reference)
        mc.use_exact(ex, binomial_check(ex["exceed_prob"], mc.exceed_prob, mc.n_samples))


def _eta_stage(config, prep, cal: CalibrationStage, sampling: SamplingStage, run, report, messages) -> list:
    """The eta table's rows (:func:`_eta_rows`), from the study's samples or a set of its own."""
    s = config.sampling
    report("eta table", 0.0)
    V, g = len(prep.vertices), prep.envelope.g
    eta_q = eta_samples(s.samples, V * g)
    if eta_q < min(s.samples, ETA_SAMPLES) and not _eta_own(config):
        messages.append(f"eta table: {eta_q} independent samples (a tenth of Q for a part of {V} vertices x "
                        f"{g} control points, to keep its cost near 10 % of the study); its part yields "
                        "carry correspondingly wider intervals")

    def unit_rho(q):
        unit = Sampler(cal.radii, eta=1.0, method="sobol" if s.method == "sobol" else "gaussian",
                       distribution="gaussian", truncate=False, seed=s.seed + ETA_SEED_OFFSET,
                       correlation=sampling.correlation)
        return run(cal.radii, None, 0, None, sampler=unit, samples=q).rho

    return _eta_rows(config, cal.mc, eta_q, unit_rho)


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


