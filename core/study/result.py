"""The result of a study (:class:`StudyResult`): everything :func:`core.study.pipeline.run_study`
computed, its ``summary.json`` and its results bundle (docs/design.md, section 4)."""

from __future__ import annotations

import platform
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy

from ..analysis.monte_carlo import MonteCarloResult
from ..envelope.volume import Envelope
from ..reference.datums import Reference
from ..reference.datums import nominal as nominal_reference
from ..version import __version__
from ..zones.radii import RadiiResult
from ..zones.tolerance import Limits
from .bundle import StudyBundle
from .config import StudyConfig

__all__ = ["StudyResult"]


@dataclass
class StudyResult:
    """Everything a study computed (see :meth:`summary` and :meth:`save`)."""

    config: StudyConfig
    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    limits: Limits
    envelope: Envelope
    zones: RadiiResult
    radii: np.ndarray
    radii_uncalibrated: np.ndarray
    calibration_factor: float
    correlation_factor: float
    mc: MonteCarloResult
    check: dict | None
    eta_rows: list
    contributors: dict
    timings: dict
    messages: list = field(default_factory=list)
    mesh_problems: list = field(default_factory=list)
    weights: object = None          # W (V, g) of the vertices, kept so callers need not rebuild it
    t_joint_edges: int = 0          # edges shared by three or more faces
    reference: Reference = field(default_factory=nominal_reference)
    measures: list = field(default_factory=list)           # core.reference.measures.Measure
    measure_summary: dict = field(default_factory=dict)    # name -> statistics
    free_mc: MonteCarloResult | None = None                # the free state beside a restrained study
    display: dict = field(default_factory=dict)            # how it is shown (e.g. {"exaggeration": 25.0})
    learned: dict | None = None                            # learned sampling: the model and its outside share

    @property
    def displacements(self) -> np.ndarray:
        """Displacements of the K kept variants, shape (K, g, 3), mm."""
        return self.mc.displacements

    def summary(self) -> dict:
        """The content of ``summary.json``."""
        cfg = self.config
        mc = self.mc
        out = {
            "name": cfg.name,
            "description": cfg.description,
            "settings": self._settings_summary(),
            "part": {
                "vertices": int(len(self.vertices)), "faces": int(len(self.faces)),
                "size_mm": np.ptp(self.vertices, axis=0).round(6).tolist(),
                "required_vertices": int(self.limits.required.sum()),
                "mesh_problems": self.mesh_problems,
                "t_joint_edges": int(self.t_joint_edges),
            },
            "envelope": {"counts": list(self.envelope.counts), "basis": self.envelope.basis,
                         "degrees": list(self.envelope.degrees),
                         "frame_size_mm": self.envelope.size.round(6).tolist()},
            "zones": self._zones_summary(),
            "calibration": None if cfg.sampling.target_yield is None else {
                "target_yield": cfg.sampling.target_yield, "factor": self.calibration_factor,
                "yield_on_calibration_set": mc.yield_,
                "check": self.check,
            },
            "correlation": {"length_mm": cfg.sampling.correlation_length,
                            "radius_factor": self.correlation_factor},
            **self._outcome_summary(),
            "contributors": self.contributors,
            "reference": self.reference.to_json(),
            "free_state": None if self.free_mc is None else _state_summary(self.free_mc),
            "restrained_state": None if self.free_mc is None else _state_summary(mc),
            "material": None if self.free_mc is None else self.reference.material.summary(),
            "measures": self.measure_summary,
            "display": dict(self.display),
            "learned": self.learned,
            "compute": mc.compute,
            "eta_table": self.eta_rows,
            "timings_s": self.timings,
            "software": versions(),
            "messages": self.messages,
        }
        return jsonable(out)

    def _settings_summary(self) -> dict:
        cfg, mc = self.config, self.mc
        return {
            "mode": cfg.zones.mode, "eta": cfg.zones.eta, "objective": cfg.zones.objective,
            "sampling": cfg.sampling.method,
            "distribution": cfg.sampling.distribution or ("uniform" if cfg.sampling.method == "uniform" else "gaussian"),
            "truncated": cfg.truncate, "seed": cfg.sampling.seed,
            "Q": int(mc.n_samples), "K": int(len(mc.displacements)),
            "target_yield": cfg.sampling.target_yield,
            "correlation_length_mm": cfg.sampling.correlation_length,
            "tolerance": cfg.tolerance_spec(), "config": cfg.to_dict(),
        }

    def _zones_summary(self) -> dict:
        z = self.zones
        return {
            "status": z.status, "per_point_rate": z.per_point_rate,
            "kkt_residual": z.kkt_residual, "rounds": z.rounds,
            "constraints_used": z.n_constraints,
            "radius_mm": value_stats(self.radii[~z.frozen]), "uncalibrated_radius_mm": value_stats(self.radii_uncalibrated[~z.frozen]),
            "frozen": int(z.frozen.sum()), "capped": int(z.capped.sum()),
            "uninfluenced": int(z.uninfluenced.sum()),
            "max_utilization": float(np.nanmax(z.utilization)),
        }

    def _outcome_summary(self) -> dict:
        """Yield, rho, deviations and risk of the study's Monte Carlo."""
        mc = self.mc
        lo, hi = mc.yield_ci()
        rho = mc.rho
        return {
            "yield": {"value": mc.yield_, "ci95": [lo, hi], "samples": int(mc.n_samples),
                      "conforming": int(mc.conform.sum())},
            "rho": {"max": float(rho.max()), "mean": float(rho.mean()),
                    "p50": float(np.quantile(rho, 0.5)), "p99": float(np.quantile(rho, 0.99)),
                    "worst_sample": int(np.argmax(rho))},
            "deviation_mm": {"max": float(np.nanmax(mc.dev_max)), "min": float(np.nanmin(mc.dev_min)),
                             "std_max": float(np.nanmax(mc.dev_std))},
            "statistics": mc.statistics,
            "statistics_check": mc.exceed_check,
            "risk": {"max_exceed_prob": float(np.nanmax(mc.exceed_prob)),
                     "vertices_at_risk": int(np.nansum(
                         (mc.exceed_prob if mc.exceed_prob_sampled is None else mc.exceed_prob_sampled) > 0)),
                     "min_cpk": float(np.nanmin(mc.cpk)),
                     "max_exceed_prob_se": float(np.nanmax(mc.exceed_prob_se()))
                     if mc.statistics == "monte_carlo" else 0.0},
        }

    def bundle(self) -> "StudyBundle":
        """The results bundle (arrays + summary) of this study."""
        arrays = {
            "vertices": self.vertices, "faces": self.faces, "normals": self.normals,
            "tol_lower": self.limits.lower, "tol_upper": self.limits.upper,
            "required": self.limits.required,
            **self.envelope.to_dict(),
            "control_points": self.envelope.control_points(),
            "radii": self.radii, "radii_uncalibrated": self.radii_uncalibrated,
            "frozen": self.zones.frozen, "capped": self.zones.capped,
            "displacements": self.mc.displacements, "rho": self.mc.rho,
            "dev_mean": self.mc.dev_mean, "dev_std": self.mc.dev_std,
            "dev_min": self.mc.dev_min, "dev_max": self.mc.dev_max,
            "exceed_prob": self.mc.exceed_prob, "cp": self.mc.cp, "cpk": self.mc.cpk,
        }
        if self.reference.sensitivity is not None:
            fix = self.reference.fixture
            arrays["fixture_sensitivity"] = self.reference.sensitivity
            arrays["fixture_points"] = np.array([f["point"] for f in fix])
            arrays["fixture_directions"] = np.array([f["direction"] for f in fix])
            arrays["fixture_vertices"] = np.array([f["vertex"] for f in fix], dtype=np.int64)
            arrays["variant_restrained"] = self.reference.deviations(
                self.weights, self.normals, self.vertices, self.mc.displacements).T
        if self.free_mc is not None:
            arrays["free_rho"] = self.free_mc.rho
            arrays["free_exceed_prob"] = self.free_mc.exceed_prob
        if self.mc.statistics == "exact":
            arrays["exceed_prob_sampled"] = self.mc.exceed_prob_sampled
        else:
            arrays["exceed_prob_se"] = self.mc.exceed_prob_se()
        if self.measures:
            arrays["measure_names"] = np.array([m.name for m in self.measures])
            arrays["measure_values"] = np.array([m.nominal for m in self.measures])[None, :] + self.mc.measure_values
        return StudyBundle(arrays, self.summary())

    def save(self, folder, overwrite: bool = False) -> Path:
        """Write the bundle into ``folder`` (see :meth:`StudyBundle.save`)."""
        return self.bundle().save(folder, overwrite=overwrite)


def _state_summary(mc) -> dict:
    """Yield, rho and risk of one state (free or restrained) of the same variants."""
    lo, hi = mc.yield_ci()
    return {"yield": mc.yield_, "ci95": [lo, hi], "rho_max": float(mc.rho.max()), "rho_mean": float(mc.rho.mean()),
            "rho_p99": float(np.quantile(mc.rho, 0.99)), "max_exceed_prob": float(np.nanmax(mc.exceed_prob))}


def value_stats(r):
    """Min, mean and max of values (None for none)."""
    r = np.asarray(r, dtype=float)
    if r.size == 0:
        return {"min": None, "mean": None, "max": None}
    return {"min": float(r.min()), "mean": float(r.mean()), "max": float(r.max())}


def versions():
    """The versions of the software a study ran with."""
    return {"pse_variation": __version__, "python": platform.python_version(),
            "numpy": np.__version__, "scipy": scipy.__version__}


def jsonable(x):
    """``x`` with numpy values made plain JSON values (non-finite floats as None)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if np.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x
