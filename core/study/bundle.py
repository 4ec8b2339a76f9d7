"""The results bundle (docs/design.md, section 4): ``study.npz``, ``summary.json`` and
``radii.csv`` in a study folder, written atomically and read back."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..envelope.volume import Envelope
from .folders import staging_folder

__all__ = ["StudyBundle", "load_study", "BUNDLE_FILES"]

BUNDLE_FILES = ("study.npz", "summary.json", "radii.csv")
#: Columns of ``measures.csv`` (written when the study has measures).
MEASURE_COLUMNS = ("name", "kind", "nominal_mm", "lsl_mm", "usl_mm", "mean_mm", "std_mm", "min_mm", "max_mm",
                   "cp", "cpk", "out_of_spec", "out_of_spec_ci95_lo", "out_of_spec_ci95_hi", "ppm")


@dataclass
class StudyBundle:
    """A results bundle: the arrays of ``study.npz`` and ``summary.json``.

    Arrays are also reachable as attributes (``bundle.radii``).
    """

    arrays: dict
    summary: dict

    def __getattr__(self, name):
        arrays = self.__dict__.get("arrays", {})
        if name in arrays:
            return arrays[name]
        raise AttributeError(name)

    @property
    def envelope(self) -> Envelope:
        return Envelope.from_dict(self.arrays)

    def reference(self, W=None):
        """The study's deviation reference, rebuilt from the bundle (``summary["reference"]``)."""
        from ..reference import datums as ref
        info = self.summary.get("reference") or {"mode": "nominal"}
        if info["mode"] == "best_fit":
            W = self.envelope.weights(self.vertices, outside="clamp") if W is None else W
            return ref.best_fit(W, self.normals, self.vertices, self.required)
        if info["mode"] == "locators":
            locs = [{"point": np.asarray(l["point"]), "direction": np.asarray(l["direction"]),
                     "name": l.get("name"), "source": l.get("source", "point")} for l in info["locators"]]
            return ref.locators(self.envelope, locs)
        if info["mode"] == "restrained":
            return self._restrained_reference(info)
        return ref.nominal()

    def _restrained_reference(self, info):
        """A restrained study's reference from its fixture influence fields (no CalculiX run): the
        fixture DOFs' points and directions as the study used them, in full precision."""
        from ..reference import datums as ref
        a = self.arrays
        if "fixture_sensitivity" not in a:
            raise ValueError("this restrained study has no fixture influence fields (fixture_sensitivity): "
                             "run it again")
        fixture = [dict(f, point=np.asarray(p, dtype=float), direction=np.asarray(m, dtype=float))
                   for f, p, m in zip(info.get("fixture") or [], a["fixture_points"], a["fixture_directions"])]
        return ref.restrained(self.envelope, fixture, a["fixture_sensitivity"], self.normals, info.get("notes"))

    def measure_shape(self, displacements, W=None, reference=None) -> dict:
        """A shape of the part (control moves ``displacements`` (g, 3), mm) measured as the study measures.

        Returns ``reference`` (mode), ``deviation`` (V,) mm, ``largest_mm`` (the largest
        |deviation| over the required vertices), ``rho`` (the largest deviation / limit) and
        ``conforms``; a restrained study adds the free state's ``free_deviation``,
        ``free_largest_mm`` and ``free_rho``. ``W``: the envelope's weights of the
        vertices, ``reference``: :meth:`reference`, if the caller has them."""
        from ..zones.tolerance import deviations as free_deviations

        W = self.envelope.weights(self.vertices, outside="clamp") if W is None else W
        ref = self.reference(W) if reference is None else reference
        D = np.asarray(displacements, dtype=float)[None]
        out = {"reference": ref.mode}
        d = ref.deviations(W, self.normals, self.vertices, D)[:, 0]
        out.update(self._judged(d, ""))
        if ref.mode == "restrained":
            out.update(self._judged(free_deviations(W, self.normals, D)[:, 0], "free_"))
        return out

    def _judged(self, d, prefix) -> dict:
        """Largest |d| and d / limit over the required vertices."""
        req = self.required.astype(bool)
        ratio = np.where(d >= 0, d / np.where(req, self.tol_upper, 1.0), d / np.where(req, self.tol_lower, -1.0))
        rho = float(np.max(ratio[req])) if req.any() else 0.0
        out = {f"{prefix}deviation": d, f"{prefix}largest_mm": float(np.max(np.abs(d[req]))) if req.any() else 0.0,
               f"{prefix}rho": rho}
        if not prefix:
            out["conforms"] = bool(rho <= 1.0 + 1e-12)
        return out

    def radii_rows(self) -> list:
        """Rows ``i, j, k, x, y, z, radius_mm, frozen`` (the paper's Table II)."""
        counts = tuple(int(c) for c in self.arrays["counts"])
        ijk = np.stack(np.unravel_index(np.arange(int(np.prod(counts))), counts), axis=1)
        P = self.arrays["control_points"]
        return [(int(a), int(b), int(c), float(x), float(y), float(z), float(r), int(f))
                for (a, b, c), (x, y, z), r, f in zip(ijk, P, self.arrays["radii"], self.arrays["frozen"])]

    def write_files(self, folder) -> None:
        """Write ``study.npz``, ``summary.json``, ``radii.csv`` (and ``measures.csv``) into an
        existing folder (not atomic)."""
        folder = Path(folder)
        np.savez_compressed(folder / "study.npz", **self.arrays)
        (folder / "summary.json").write_text(json.dumps(self.summary, indent=2) + "\n", encoding="utf-8")
        with open(folder / "radii.csv", "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(["i", "j", "k", "x", "y", "z", "radius_mm", "frozen"])
            for i, j, k, x, y, z, r, f in self.radii_rows():
                w.writerow([i, j, k, f"{x:.6f}", f"{y:.6f}", f"{z:.6f}", f"{r:.6f}", f])
        measures = self.summary.get("measures") or {}
        if measures:
            with open(folder / "measures.csv", "w", newline="", encoding="utf-8") as fh:
                w = csv.writer(fh)
                w.writerow(MEASURE_COLUMNS)
                for name, m in measures.items():
                    lo, hi = m["out_of_spec_ci95"]
                    w.writerow([name, m["kind"], *(f"{m[k]:.6g}" for k in ("nominal", "lsl", "usl", "mean", "std",
                                                                            "min", "max", "cp", "cpk",
                                                                            "out_of_spec")),
                                f"{lo:.6g}", f"{hi:.6g}", f"{m['ppm']:.6g}"])

    def save(self, folder, overwrite: bool = False) -> Path:
        """Write ``study.npz``, ``summary.json``, ``radii.csv`` into ``folder``.

        The files are written into a staging folder beside it and moved into
        place at the end (see :class:`core.study.folders.staging_folder`): a failure
        never leaves a half-written bundle; a folder holding an earlier study
        is replaced only with ``overwrite``, and a folder of other files never.
        """
        with staging_folder(folder, kind="study", overwrite=overwrite) as tmp:
            self.write_files(tmp)
        return Path(folder)


def load_study(folder) -> StudyBundle:
    """Read a results bundle written by :meth:`StudyResult.save`."""
    folder = Path(folder)
    missing = [f for f in BUNDLE_FILES if not (folder / f).is_file()]
    if missing:
        raise ValueError(f"{folder} is not a study folder: missing {', '.join(missing)}")
    with np.load(folder / "study.npz", allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    return StudyBundle(arrays, summary)
