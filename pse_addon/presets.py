"""Study presets (TOML) <-> the part's settings; the shipped and the user's presets."""

from __future__ import annotations

from pathlib import Path

import bpy

from .. import core

SHIPPED = Path(__file__).resolve().parents[1] / "presets"


#: Blender's preset subfolder (``scripts/presets/pse_variation`` of the user's resources).
PRESET_SUBDIR = "pse_variation"


def user_dir(create: bool = False) -> Path:
    """Folder of the user's saved presets: Blender's own preset location for this tool."""
    return Path(bpy.utils.user_resource("SCRIPTS", path=f"presets/{PRESET_SUBDIR}", create=create))


def search_paths() -> list[str]:
    """Where the preset menu looks: the shipped presets, then every preset folder Blender knows."""
    return [str(SHIPPED)] + [p for p in bpy.utils.preset_paths(PRESET_SUBDIR) if Path(p) != SHIPPED]


def list_presets() -> list[tuple[str, Path, bool]]:
    """(name, path, is_user) for the shipped presets, then the user's."""
    out = [(p.stem, p, False) for p in sorted(SHIPPED.glob("*.toml"))]
    udir = user_dir()
    if udir.is_dir():
        out += [(p.stem, p, True) for p in sorted(udir.glob("*.toml"))]
    return out


def config_from_settings(s, frozen=None, samples=None, variants=None) -> "core.StudyConfig":
    """The engine's StudyConfig for the settings ``s`` (object.pse)."""
    tol = {"limit": s.limit} if s.tolerance_kind == "LIMIT" else \
        {"profile": s.profile} if s.tolerance_kind == "PROFILE" else {"lower": s.lower, "upper": s.upper}
    regions = [{"group": r.group, "limit": r.limit} for r in s.regions if r.group and not r.exclude]
    exclude = [r.group for r in s.regions if r.group and r.exclude]
    env = {"counts": list(s.counts), "basis": s.basis, "frame": s.frame, "padding": s.padding}
    if s.basis != "bezier":
        env["degree"] = [min(d, c - 1) for d, c in zip(s.degree, s.counts)]
    data = {
        "name": s.study_name or "study",
        "description": s.study_description,
        "envelope": env,
        "tolerance": {**tol, "regions": regions, "exclude": exclude},
        "zones": {"mode": s.mode, "eta": s.eta, "objective": s.objective,
                  "frozen": [list(map(int, f)) for f in (frozen or [])], "max_radius": s.max_radius},
        "sampling": {"method": s.sampling, "samples": int(samples or s.samples),
                     "variants": int(min(variants or s.variants, samples or s.samples)), "seed": s.seed,
                     "correlation_length": s.correlation_length,
                     **({"target_yield": s.target_yield} if s.use_target_yield else {})},
    }
    if not (s.limit > 0 if s.tolerance_kind == "LIMIT" else s.profile > 0 if s.tolerance_kind == "PROFILE" else True):
        raise ValueError("tolerance must be > 0: with a zero limit no control point could move")
    return core.StudyConfig.from_dict(data)


def apply_config(s, cfg) -> list:
    """Set the settings ``s`` from a StudyConfig. Returns the frozen entries of the preset."""
    s.study_name, s.study_description = cfg.name, cfg.description
    t = cfg.tolerance
    if t.lower is not None:
        s.tolerance_kind, s.lower, s.upper = "LOWER_UPPER", t.lower, t.upper
    elif t.profile is not None:
        s.tolerance_kind, s.profile = "PROFILE", t.profile
    else:
        s.tolerance_kind, s.limit = "LIMIT", t.limit
    s.regions.clear()
    for reg in t.regions:
        r = s.regions.add()
        r.group = reg["group"]
        r.limit = reg.get("limit", 0.5 * reg.get("profile", 2 * s.limit))
    for name in t.exclude:
        r = s.regions.add()
        r.group, r.exclude = name, True
    e = cfg.envelope
    s.counts = e.counts
    s.basis = e.basis
    if e.degree is not None:
        s.degree = e.degree if isinstance(e.degree, list) else [e.degree] * 3
    s.frame, s.padding = e.frame, e.padding
    z = cfg.zones
    s.mode, s.eta, s.objective, s.max_radius = z.mode, z.eta, z.objective, z.max_radius
    smp = cfg.sampling
    s.sampling = smp.method
    s.samples, s.variants, s.seed = smp.samples, max(1, smp.variants), smp.seed
    s.use_target_yield = smp.target_yield is not None
    if smp.target_yield is not None:
        s.target_yield = smp.target_yield
    s.correlation_length = smp.correlation_length
    return z.frozen


def to_toml(s, name: str, frozen=None) -> str:
    """The settings as a preset file (the schema of presets/*.toml)."""
    cfg = config_from_settings(s, frozen)
    d = cfg.to_dict()

    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace('\\', '\\\\').replace('"', '\\"') + '"'
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        return repr(v)

    lines = ["# Saved from Blender (PSE Variation).", f"name = {value(name)}",
             f"description = {value(s.study_description)}", ""]
    for section in ("envelope", "tolerance", "zones", "sampling"):
        lines.append(f"[{section}]")
        for k, v in d[section].items():
            if v is None or (k == "chunk"):
                continue
            lines.append(f"{k} = {value(v)}")
        lines.append("")
    return "\n".join(lines)
