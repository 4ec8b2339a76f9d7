"""Study settings: the preset schema, TOML loading, overrides and validation.

A preset is a TOML file with the sections ``[envelope]``, ``[tolerance]``,
``[zones]``, ``[sampling]`` and ``[reference]``, a list ``[[measures]]``, and
optional top-level ``name`` and ``description``. Every field has a default; an unknown section or key, or a
value of the wrong type or range, is a ``ValueError`` that names it.
"""

from __future__ import annotations

import copy
import tomllib
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from . import checks

__all__ = ["StudyConfig", "EnvelopeConfig", "ToleranceConfig", "ZonesConfig", "SamplingConfig",
           "ReferenceConfig", "MaterialConfig", "FixtureConfig"]


@dataclass
class EnvelopeConfig:
    """``[envelope]``: the control volume."""

    counts: list = field(default_factory=lambda: [2, 3, 4])   # control points along u, v, w
    basis: str = "bezier"                                      # bezier | bspline | nurbs
    degree: object = None                                      # int or [du, dv, dw]; bspline / nurbs
    knots: object = None                                       # [[...], [...], [...]] interior knots
    weights: object = None                                     # NURBS weights, g values
    frame: str = "aabb"                                        # aabb | oriented
    padding: float = 0.02                                      # per face, fraction of the largest side


@dataclass
class ToleranceConfig:
    """``[tolerance]``: deviation limits along the normal, mm.

    Give one of ``limit`` (|d| <= limit), ``profile`` (ISO 1101 zone width:
    |d| <= profile / 2) or ``lower`` and ``upper``; with none of them the limit
    is 1 mm (:data:`DEFAULT_LIMIT`). ``regions`` override the limits on named
    vertex groups; ``exclude`` lists groups with no requirement.
    """

    limit: object = None
    profile: object = None
    lower: object = None
    upper: object = None
    regions: list = field(default_factory=list)   # [{group = "flange", limit = 0.5}, ...]
    exclude: list = field(default_factory=list)   # ["hole_rims", ...]


@dataclass
class ZonesConfig:
    """``[zones]``: how the tolerance becomes control-point radii."""

    mode: str = "worst_case"          # worst_case | statistical
    eta: float = 3.0                  # reliability coefficient: sigma = r / eta
    objective: str = "max_volume"     # max_volume | uniform | max_min
    frozen: list = field(default_factory=list)   # [[i, j, k], "w=0", ...]
    max_radius: float = 10.0          # mm; 0 = no cap
    sample_points: object = None      # None = every vertex, or a number of points


@dataclass
class SamplingConfig:
    """``[sampling]``: stage II Monte Carlo."""

    method: str = "gaussian"          # gaussian | uniform | sobol | learned
    distribution: object = None       # for sobol: gaussian (default) | uniform
    truncate: object = None           # None = auto: truncated in worst_case, not in statistical
    samples: int = 10000              # Q, variants analysed
    variants: int = 50                # K, variants kept (shape keys)
    seed: int = 0
    target_yield: object = None       # e.g. 0.9973: calibrate radii to this part-level yield
    correlation_length: float = 0.0   # mm; 0 = independent control points
    chunk: int = 1024                 # samples per analysis chunk (memory, not results)
    model: object = None              # method = "learned": learn.npz (relative to the preset)


@dataclass
class ReferenceConfig:
    """``[reference]``: how deviations are measured (see :mod:`core.reference.datums`)."""

    mode: str = "nominal"             # nominal | best_fit | locators
    locators: list = field(default_factory=list)   # [{point = [x, y, z] | group = "g", direction = ...}, ...]


@dataclass
class MaterialConfig:
    """``[material]``: the shell model of the restrained analysis (mm, MPa). ``None``: from the
    study's CAE deck (``*SHELL SECTION`` / ``*ELASTIC``) if it has them, else 1.0 mm steel."""

    thickness: object = None          # mm
    E: object = None                  # MPa
    nu: object = None


@dataclass
class FixtureConfig:
    """``[fixture]``: the fixture of the restrained analysis; each point is one constrained DOF."""

    points: list = field(default_factory=list)   # [{point | group, direction = x | y | z, kind = locator | clamp}]


@dataclass
class ComputeConfig:
    """``[compute]``: where the Monte Carlo runs."""

    scheduler: object = None          # a Dask distributed scheduler, "tcp://host:port"; None = this process


_SECTIONS = {"envelope": EnvelopeConfig, "tolerance": ToleranceConfig,
             "zones": ZonesConfig, "sampling": SamplingConfig, "reference": ReferenceConfig,
             "material": MaterialConfig, "fixture": FixtureConfig, "compute": ComputeConfig}
_TOP = ("name", "description")
_LIMIT_KINDS = ("limit", "profile", "lower", "upper")
#: The limit |d| <= 1 mm when a preset gives no tolerance.
DEFAULT_LIMIT = 1.0


@dataclass
class StudyConfig:
    """All settings of a study (see the README for the schema)."""

    name: str = "study"
    description: str = ""
    envelope: EnvelopeConfig = field(default_factory=EnvelopeConfig)
    tolerance: ToleranceConfig = field(default_factory=ToleranceConfig)
    zones: ZonesConfig = field(default_factory=ZonesConfig)
    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    material: MaterialConfig = field(default_factory=MaterialConfig)
    fixture: FixtureConfig = field(default_factory=FixtureConfig)
    compute: ComputeConfig = field(default_factory=ComputeConfig)
    measures: list = field(default_factory=list)   # [[measures]]: name, point | group, direction, lsl, usl, mate
    #: The preset file this came from (mating-surface files are relative to it); not a setting.
    source: object = field(default=None, compare=False, repr=False)

    def input_files(self) -> list:
        """The files this study reads besides its part (mating surfaces given by file), as paths."""
        return [checks.beside_preset(self.source, m["mate"]) for m in self.measures
                if isinstance(m.get("mate"), str) and not m["mate"].startswith(("builtin:", "part:"))]

    # ---------------------------------------------------------------- load
    @classmethod
    def from_toml(cls, path, **overrides) -> "StudyConfig":
        """Read a preset, then apply ``overrides`` (see :meth:`with_overrides`)."""
        path = Path(path)
        try:
            text = checks.read_preset_text(path)
        except FileNotFoundError:
            raise ValueError(f"preset not found: {path}") from None
        except IsADirectoryError:
            raise ValueError(f"the preset {path} is a folder, not a TOML file") from None
        except UnicodeDecodeError:
            raise ValueError(f"{path.name} is not a text (TOML) file") from None
        except OSError as exc:
            raise ValueError(f"cannot read the preset {path}: {exc.strerror or exc}") from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{path.name} is not valid TOML: {exc}") from None
        try:
            cfg = cls.from_dict(data)
        except ValueError as exc:
            raise ValueError(f"{path.name}: {exc}") from None
        cfg.source = path.resolve()
        return cfg.with_overrides(**overrides) if overrides else cfg

    @classmethod
    def from_dict(cls, data: dict) -> "StudyConfig":
        """Build from nested dicts (the TOML structure, or :meth:`to_dict`); validates everything.

        ``None`` values mean "not given" (the default applies), so
        ``StudyConfig.from_dict(cfg.to_dict())`` reproduces ``cfg`` exactly.
        """
        if not isinstance(data, dict):
            raise ValueError("a preset must be a table of sections")
        cfg = cls()
        valid_top = ", ".join(list(_TOP) + [f"[{s}]" for s in _SECTIONS] + ["[[measures]]"])
        for key, value in data.items():
            if key == "measures":
                if not isinstance(value, list):
                    raise ValueError("'measures' must be a list of tables [[measures]]")
                cfg.measures = copy.deepcopy(value)
            elif key in _TOP:
                if not isinstance(value, str):
                    raise ValueError(f"'{key}' must be a string")
                setattr(cfg, key, value)
            elif key in _SECTIONS:
                if not isinstance(value, dict):
                    raise ValueError(f"'{key}' must be a section [{key}]")
                section = getattr(cfg, key)
                names = [f.name for f in fields(section)]
                for k, v in value.items():
                    if k not in names:
                        raise ValueError(f"unknown key '{k}' in [{key}]; valid keys: {', '.join(names)}")
                    setattr(section, k, copy.deepcopy(v))
            else:
                raise ValueError(f"unknown key or section '{key}'; valid: {valid_top}")
        cfg.validate()
        return cfg

    def with_overrides(self, **overrides) -> "StudyConfig":
        """A copy with some values replaced.

        Keys are field names (``samples=1000``, ``mode="statistical"``) or
        ``"section.key"`` strings passed through a dict (``**{"zones.eta": 2}``).
        A value of ``None`` leaves the field as it is.
        """
        data = self.to_dict()
        index = {}
        for section in _SECTIONS:
            for f in fields(_SECTIONS[section]):
                index.setdefault(f.name, section)    # "mode" is the zones' (reference.mode spelled out)
        for key, value in overrides.items():
            if value is None:
                continue
            if "." in key:
                section, _, name = key.partition(".")
                if section not in _SECTIONS:
                    raise ValueError(f"unknown section '{section}' in override '{key}'")
            elif key in _TOP:
                data[key] = value
                continue
            elif key in index:
                section, name = index[key], key
            else:
                raise ValueError(f"unknown setting '{key}'; valid: {', '.join(sorted(index))}")
            if section == "tolerance" and name in _LIMIT_KINDS and data["tolerance"].get(name) is None:
                # An override of the kind of limit replaces the preset's kind.
                for other in _LIMIT_KINDS:
                    if other not in overrides:
                        data["tolerance"][other] = None
            data[section][name] = value
        out = StudyConfig.from_dict(data)
        out.source = self.source
        return out

    def to_dict(self) -> dict:
        """Nested plain dict (JSON friendly; ``None`` = not given)."""
        return {"name": self.name, "description": self.description,
                **{s: asdict(getattr(self, s)) for s in _SECTIONS},
                "measures": copy.deepcopy(self.measures)}

    def to_toml(self, header: str = "") -> str:
        """The configuration as a preset file; ``from_toml`` of it gives this configuration back."""
        d = self.to_dict()
        lines = [f"# {line}" if line else "#" for line in header.splitlines()]
        lines += [f"name = {_toml_value(d['name'])}", f"description = {_toml_value(d['description'])}", ""]
        for section in _SECTIONS:
            lines.append(f"[{section}]")
            for k, v in d[section].items():
                if v is not None:
                    lines.append(f"{k} = {_toml_value(v)}")
            lines.append("")
        for m in d["measures"]:
            lines.append("[[measures]]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in m.items()]
            lines.append("")
        return "\n".join(lines)

    # ---------------------------------------------------------------- checks
    def validate(self) -> None:
        """Raise ``ValueError`` naming the first bad value (the sections in the preset's order)."""
        checks.check_compute(self.compute)
        checks.check_envelope(self.envelope)
        checks.check_tolerance(self.tolerance)
        checks.check_zones(self.zones, self.envelope)
        checks.check_sampling(self.sampling)
        checks.check_reference(self.reference)
        checks.check_material(self.material)
        checks.check_fixture(self.fixture, self.reference)
        checks.check_measures(self.measures)

    # ---------------------------------------------------------------- derived
    @property
    def truncate(self) -> bool:
        """Whether Gaussian sampling is truncated to the balls."""
        if self.sampling.truncate is not None:
            return self.sampling.truncate
        return self.zones.mode == "worst_case"

    def tolerance_spec(self) -> dict:
        """The default limits as ``{"lower": .., "upper": ..}`` in mm."""
        t = self.tolerance
        if t.lower is not None:
            return {"lower": float(t.lower), "upper": float(t.upper)}
        if t.profile is not None:
            return {"lower": -0.5 * float(t.profile), "upper": 0.5 * float(t.profile)}
        limit = DEFAULT_LIMIT if t.limit is None else float(t.limit)
        return {"lower": -limit, "upper": limit}


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, float):
        return repr(v)           # shortest repr: reads back to the same float
    return str(int(v))
