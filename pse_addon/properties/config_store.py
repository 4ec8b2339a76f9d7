"""The study configuration of a part, kept whole on the object.

The part holds its complete :class:`core.StudyConfig` as JSON in the ID
property :data:`names.CONFIG`: every key of the preset schema, including those
the panel has no widget for (knots, NURBS weights, ``sample_points``,
``distribution``, ``truncate``, per-region lower / upper limits, frozen rows).
The panel's properties (``object.pse``) are views of it through get / set
functions, so nothing is lost to float32 widgets or to a missing widget, and
``config_of(part)`` is exactly what the user gave (an Apply Preset followed by
Generate runs the preset as written). Validation is the engine's: a value is
stored as entered and checked by ``StudyConfig.from_dict`` when a study runs.
"""

from __future__ import annotations

import json

import numpy as np

from ... import core
from .. import names

#: Keys the panel has no widget for: shown read-only, kept and saved unchanged.
NO_WIDGET = (("envelope", "knots"), ("envelope", "weights"), ("zones", "sample_points"),
             ("sampling", "distribution"), ("sampling", "truncate"), ("sampling", "chunk"), ("sampling", "model"))

_cache: dict = {}


def _default() -> dict:
    return core.StudyConfig().to_dict()


def raw(part) -> dict:
    """The stored configuration as a nested dict (a fresh copy; defaults when none is stored)."""
    text = part.get(names.CONFIG)
    if not isinstance(text, str):
        return _default()
    data = _cache.get(text)
    if data is None:
        try:
            data = json.loads(text)
        except ValueError:
            data = _default()
        data = _with_defaults(data)
        _cache.clear()
        _cache[text] = data
    return json.loads(json.dumps(data))


def _with_defaults(data: dict) -> dict:
    """Sections and keys a configuration stored by an earlier version lacks, at their defaults."""
    out = _default()
    for key, value in data.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key].update(value)
        else:
            out[key] = value
    return out


def write(part, data: dict) -> None:
    """Store a nested dict as the part's configuration (not validated here)."""
    part[names.CONFIG] = json.dumps(data, sort_keys=True)
    sync_lists(part, data)


def store(part, cfg: "core.StudyConfig") -> None:
    """Store a validated configuration (a preset, or what the command line ran)."""
    write(part, cfg.to_dict())


def config_of(part) -> "core.StudyConfig":
    """The part's configuration as the engine's StudyConfig (validated: ValueError names a bad value)."""
    return core.StudyConfig.from_dict(raw(part))


def get(part, section: str, key: str):
    return raw(part)[section].get(key)


def put(part, section: str, key: str, value) -> None:
    data = raw(part)
    data[section][key] = value
    write(part, data)


# ------------------------------------------------------------ regions
def region_entries(data: dict) -> list:
    """Tolerance regions then excluded groups, as the panel lists them:
    dicts with ``group`` and ``kind`` (LIMIT, PROFILE, LOWER_UPPER, EXCLUDE)."""
    t = data["tolerance"]
    out = []
    for reg in t.get("regions") or []:
        kind = "LOWER_UPPER" if "lower" in reg else "PROFILE" if "profile" in reg else "LIMIT"
        out.append({**reg, "kind": kind})
    out += [{"group": g, "kind": "EXCLUDE"} for g in t.get("exclude") or []]
    return out


def set_region_entries(data: dict, entries: list) -> None:
    regions, exclude = [], []
    for e in entries:
        if e["kind"] == "EXCLUDE":
            exclude.append(e["group"])
        else:
            regions.append({k: v for k, v in e.items() if k != "kind"})
    data["tolerance"]["regions"], data["tolerance"]["exclude"] = regions, exclude


def list_of(data: dict, which: str) -> list:
    """The configuration's list behind a panel list: ``locators``, ``measures`` or ``fixture_points``."""
    if which == "locators":
        return data.setdefault("reference", {}).setdefault("locators", [])
    if which == "fixture_points":
        return data.setdefault("fixture", {}).setdefault("points", [])
    return data.setdefault("measures", [])


def sync_lists(part, data=None) -> None:
    """Give ``part.pse.regions`` / ``locators`` / ``measures`` / ``fixture_points`` one (stateless) item
    per entry."""
    data = raw(part) if data is None else data
    for coll, n in ((part.pse.regions, len(region_entries(data))),
                    (part.pse.locators, len(list_of(data, "locators"))),
                    (part.pse.measures, len(list_of(data, "measures"))),
                    (part.pse.fixture_points, len(list_of(data, "fixture_points")))):
        while len(coll) > n:
            coll.remove(len(coll) - 1)
        while len(coll) < n:
            coll.add()


# ------------------------------------------------------------ frozen control points
def frozen_mask(part, counts=None) -> np.ndarray:
    """Frozen flags (g,) of the stored ``zones.frozen`` for ``counts`` (default: the stored counts).

    Raises ValueError for entries that do not fit the net (the engine's message)."""
    data = raw(part)
    counts = tuple(data["envelope"]["counts"]) if counts is None else tuple(counts)
    frozen = [tuple(f) if isinstance(f, list) else f for f in data["zones"].get("frozen") or []]
    return core.resolve_frozen(frozen or None, counts)


def set_frozen_points(part, counts, indices, freeze: bool) -> np.ndarray:
    """Freeze or unfreeze control points (flat indices J); returns the new mask.

    Freezing appends the points to the stored list (rows such as ``"w=0"`` are
    kept as given); unfreezing rewrites the list as the remaining points."""
    mask = frozen_mask(part, counts)
    new = mask.copy()
    new[np.asarray(indices, dtype=np.int64)] = freeze
    if new.all():
        raise ValueError("that would freeze every control point: nothing could move")
    data = raw(part)
    if freeze:
        added = [list(map(int, np.unravel_index(J, counts))) for J in np.flatnonzero(new & ~mask)]
        data["zones"]["frozen"] = list(data["zones"].get("frozen") or []) + added
    else:
        data["zones"]["frozen"] = [list(map(int, np.unravel_index(J, counts))) for J in np.flatnonzero(new)]
    write(part, data)
    return new


def describe_no_widget(data: dict) -> list:
    """``(section, key, text)`` of the keys without a widget that the configuration sets."""
    out = []
    for section, key in NO_WIDGET:
        v = data[section].get(key)
        if v is None or (section, key) == ("sampling", "chunk") and v == core.StudyConfig().sampling.chunk:
            continue
        text = json.dumps(v)
        out.append((section, key, text if len(text) <= 60 else text[:57] + "..."))
    return out


def float_from_widget(value: float) -> float:
    """The decimal a user typed into a float32 widget (its shortest float32 repr), as a float64."""
    return float(np.format_float_positional(np.float32(value), unique=True, trim="-"))
