"""Results kept in the .blend (an ID property on the part), so that a saved file
reopens with its study intact, without recomputing."""

from __future__ import annotations

import json

import numpy as np

from .. import names


def save_results(part, result, mm_per_unit) -> None:
    """Store what the panels and a re-opened file need (summary, radii, variants)."""
    env = result.envelope
    data = {
        "summary": json.dumps(result.summary()),
        "mm_per_unit": float(mm_per_unit),
        "radii": result.radii.tolist(),
        "radii_uncalibrated": result.radii_uncalibrated.tolist(),
        "frozen": result.zones.frozen.astype(int).tolist(),
        "displacements": np.asarray(result.displacements).ravel().tolist(),
        "n_variants": int(len(result.displacements)),
        "rho": result.mc.rho.tolist(),
    }
    data.update(_envelope_fields(env))
    _store_fixture(part, data, result.reference)
    part[names.RESULTS] = data


def _store_fixture(part, data, reference) -> None:
    """A restrained study's fixture DOFs into ``data`` and its influence fields S into their own ID
    property (float32, read back without a Python list: 29 MB at 100k vertices and 12 DOFs); nothing,
    and an earlier study's fields removed, for another reference."""
    if reference is None or reference.mode != "restrained":
        if names.FIXTURE_FIELDS in part:
            del part[names.FIXTURE_FIELDS]
        return
    data["fixture"] = json.dumps([{"name": f["name"], "kind": f["kind"], "vertex": int(f["vertex"]),
                                   "point": [float(x) for x in f["point"]],
                                   "direction": [float(x) for x in f["direction"]],
                                   "snap_mm": float(f["snap_mm"])} for f in reference.fixture])
    part[names.FIXTURE_FIELDS] = np.ascontiguousarray(reference.sensitivity, dtype=np.float32).ravel()


def _load_fixture(part, d, out) -> None:
    """The stored fixture DOFs and influence fields (N, V, 3), where the study is restrained."""
    fields = part.get(names.FIXTURE_FIELDS)
    if "fixture" not in d or fields is None:
        return
    fixture = [dict(f, point=np.asarray(f["point"]), direction=np.asarray(f["direction"]))
               for f in json.loads(d["fixture"])]
    S = np.asarray(fields, dtype=np.float32).astype(float)
    if fixture and S.size % (3 * len(fixture)) == 0:
        out["fixture"] = fixture
        out["fixture_sensitivity"] = S.reshape(len(fixture), -1, 3)


def _envelope_fields(env) -> dict:
    """The envelope as flat ID-property values (``env_`` keys)."""
    out = {}
    for k, v in env.to_dict().items():
        arr = np.asarray(v)
        out["env_" + k] = str(arr) if arr.dtype.kind in "US" else arr.ravel().tolist()
    return out


def save_zones(part, zones, env, mm_per_unit, reference=None) -> None:
    """Store radii alone (zones computed, no variants yet), and a restrained study's fixture."""
    data = {"radii": zones.radii.tolist(), "frozen": zones.frozen.astype(int).tolist(),
            "mm_per_unit": float(mm_per_unit), "n_variants": 0}
    data.update(_envelope_fields(env))
    _store_fixture(part, data, reference)
    part[names.RESULTS] = data


def load_results(part) -> dict | None:
    """The stored results as numpy arrays (``summary`` parsed), or None."""
    raw = part.get(names.RESULTS)
    if raw is None:
        return None
    d = raw.to_dict() if hasattr(raw, "to_dict") else dict(raw)
    out = {"mm_per_unit": float(d.get("mm_per_unit", 1.0)), "n_variants": int(d.get("n_variants", 0))}
    if "summary" in d:
        out["summary"] = json.loads(d["summary"])
    for k in ("radii", "radii_uncalibrated", "rho"):
        if k in d:
            out[k] = np.asarray(d[k], dtype=float)
    out["frozen"] = np.asarray(d["frozen"], dtype=bool)
    g = len(out["frozen"])
    if "displacements" in d:
        out["displacements"] = np.asarray(d["displacements"], dtype=float).reshape(-1, g, 3)
    env = {}
    for k, v in d.items():
        if k.startswith("env_"):
            env[k[4:]] = v
    out["envelope"] = _envelope_from(env)
    _load_fixture(part, d, out)
    return out


def _envelope_from(env):
    from ... import core

    arrays = {
        "frame_origin": np.asarray(env["frame_origin"], dtype=float),
        "frame_axes": np.asarray(env["frame_axes"], dtype=float).reshape(3, 3),
        "frame_size": np.asarray(env["frame_size"], dtype=float),
        "counts": np.asarray(env["counts"], dtype=int),
        "basis": env["basis"],
        "degrees": np.asarray(env["degrees"], dtype=int),
    }
    for n in ("knots_u", "knots_v", "knots_w", "weights"):
        if n in env:
            arrays[n] = np.asarray(env[n], dtype=float)
    return core.Envelope.from_dict(arrays)
