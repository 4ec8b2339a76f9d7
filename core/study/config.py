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

from ..envelope.basis import BASES
from ..envelope.volume import check_weights, make_bases
from ..reference.datums import MODES as REFERENCE_MODES
from ..sampling.sampler import DISTRIBUTIONS, METHODS
from ..zones.radii import MODES, OBJECTIVES, resolve_frozen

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
_MEASURE_KEYS = ("name", "point", "group", "direction", "lsl", "usl", "mate")
_LOCATOR_KEYS = ("name", "point", "group", "direction")
_FIXTURE_KEYS = ("name", "point", "group", "direction", "kind")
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

    # ---------------------------------------------------------------- load
    @classmethod
    def from_toml(cls, path, **overrides) -> "StudyConfig":
        """Read a preset, then apply ``overrides`` (see :meth:`with_overrides`)."""
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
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
        """Raise ``ValueError`` naming the first bad value."""
        e, t, z, s = self.envelope, self.tolerance, self.zones, self.sampling
        sched = self.compute.scheduler
        if sched is not None and (not isinstance(sched, str) or "://" not in sched or not sched.split("://", 1)[1]):
            raise ValueError(f"compute.scheduler must be a Dask scheduler address such as "
                             f"'tcp://host:8786', got {sched!r}")
        _int_list(e.counts, "envelope.counts", 3, minimum=2)
        _choice(e.basis, "envelope.basis", BASES)
        if e.degree is not None:
            if isinstance(e.degree, list):
                _int_list(e.degree, "envelope.degree", 3, minimum=1)
            else:
                _integer(e.degree, "envelope.degree", minimum=1)
        if e.knots is not None and (not isinstance(e.knots, list) or len(e.knots) != 3
                                    or not all(isinstance(k, list) and all(_is_number(x) for x in k)
                                               for k in e.knots)):
            raise ValueError("envelope.knots must be a list of three knot lists of numbers (u, v, w)")
        if e.weights is not None and (not isinstance(e.weights, list) or not all(_is_number(x) for x in e.weights)):
            raise ValueError("envelope.weights must be a list of numbers (one per control point)")
        _choice(e.frame, "envelope.frame", ("aabb", "oriented"))
        _number(e.padding, "envelope.padding", minimum=0.0)
        _check_basis(e)

        if t.limit is not None:
            _number(t.limit, "tolerance.limit", positive=True)
        if t.profile is not None:
            _number(t.profile, "tolerance.profile", positive=True)
        if (t.lower is None) != (t.upper is None):
            raise ValueError("tolerance.lower and tolerance.upper must be given together")
        if t.lower is not None:
            _number(t.lower, "tolerance.lower")
            _number(t.upper, "tolerance.upper")
            if t.lower > 0 or t.upper < 0:
                raise ValueError(f"tolerance: need lower <= 0 <= upper, got lower={t.lower}, upper={t.upper}")
            if min(t.upper, -t.lower) <= 0:
                raise ValueError("tolerance: both lower and upper must be non-zero (zones are balls)")
        given = [k for k in ("limit", "profile", "lower") if getattr(t, k) is not None]
        if len(given) > 1:
            raise ValueError("tolerance: give only one of 'limit', 'profile' or 'lower'/'upper'")
        if not isinstance(t.regions, list):
            raise ValueError("tolerance.regions must be a list of tables")
        for i, reg in enumerate(t.regions):
            if not isinstance(reg, dict) or "group" not in reg:
                raise ValueError(f"tolerance.regions[{i}] must be a table with a 'group'")
            unknown = set(reg) - {"group", "limit", "profile", "lower", "upper"}
            if unknown:
                raise ValueError(f"tolerance.regions[{i}]: unknown key '{sorted(unknown)[0]}'; "
                                 "valid keys: group, limit, profile, lower, upper")
            kinds = [k for k in ("limit", "profile", "lower") if k in reg]
            if len(kinds) != 1 or ("lower" in reg) != ("upper" in reg):
                raise ValueError(f"tolerance.regions[{i}] needs one of 'limit', 'profile' or 'lower'+'upper'")
            if not isinstance(reg["group"], str) or not reg["group"]:
                raise ValueError(f"tolerance.regions[{i}].group must be the name of a vertex group")
            for k in ("limit", "profile"):
                if k in reg:
                    _number(reg[k], f"tolerance.regions[{i}].{k}", positive=True)
            if "lower" in reg:
                _number(reg["lower"], f"tolerance.regions[{i}].lower")
                _number(reg["upper"], f"tolerance.regions[{i}].upper")
                if reg["lower"] >= 0 or reg["upper"] <= 0:
                    raise ValueError(f"tolerance.regions[{i}] ('{reg['group']}'): need lower < 0 < upper, "
                                     f"got lower={reg['lower']}, upper={reg['upper']}")
        if not isinstance(t.exclude, list) or not all(isinstance(x, str) for x in t.exclude):
            raise ValueError("tolerance.exclude must be a list of group names")

        _choice(z.mode, "zones.mode", MODES)
        _number(z.eta, "zones.eta", positive=True)
        _choice(z.objective, "zones.objective", OBJECTIVES)
        if not isinstance(z.frozen, list):
            raise ValueError("zones.frozen must be a list of [i, j, k] or 'u=0'-style rows")
        try:
            frozen = resolve_frozen([tuple(f) if isinstance(f, list) else f for f in z.frozen] or None,
                                    tuple(e.counts))
        except ValueError as exc:
            raise ValueError(f"zones.frozen: {exc}") from None
        if frozen.all():
            raise ValueError("zones.frozen: all control points are frozen: nothing may move, "
                             "so there is no zone to compute")
        _number(z.max_radius, "zones.max_radius", minimum=0.0)
        if z.sample_points is not None:
            _integer(z.sample_points, "zones.sample_points", minimum=1)

        _choice(s.method, "sampling.method", METHODS + ("learned",))
        if s.method == "learned":
            if not isinstance(s.model, str) or not s.model:
                raise ValueError("sampling.method = 'learned' needs sampling.model, the learn.npz of a batch "
                                 "(cli.py learn)")
            for key, value, default in (("distribution", s.distribution, None), ("target_yield", s.target_yield, None),
                                        ("correlation_length", s.correlation_length, 0.0)):
                if value != default:
                    raise ValueError(f"sampling.{key} does not apply to learned sampling (the model is the "
                                     "distribution)")
        elif s.model is not None:
            raise ValueError("sampling.model applies to method = 'learned' only")
        if s.distribution is not None:
            _choice(s.distribution, "sampling.distribution", DISTRIBUTIONS)
            if s.method != "sobol" and s.distribution != s.method:
                raise ValueError("sampling.distribution applies to method = 'sobol' only")
        if s.truncate is not None and not isinstance(s.truncate, bool):
            raise ValueError("sampling.truncate must be true or false")
        _integer(s.samples, "sampling.samples", minimum=1)
        _integer(s.variants, "sampling.variants", minimum=0)
        if s.variants > s.samples:
            raise ValueError(f"sampling.variants ({s.variants}) cannot exceed sampling.samples ({s.samples})")
        _integer(s.seed, "sampling.seed", minimum=0)
        if s.target_yield is not None:
            _number(s.target_yield, "sampling.target_yield")
            if not 0 < s.target_yield < 1:
                raise ValueError(f"sampling.target_yield must lie strictly between 0 and 1, got {s.target_yield}")
        _number(s.correlation_length, "sampling.correlation_length", minimum=0.0)
        _integer(s.chunk, "sampling.chunk", minimum=1)

        r = self.reference
        _choice(r.mode, "reference.mode", REFERENCE_MODES)
        if not isinstance(r.locators, list):
            raise ValueError("reference.locators must be a list of tables")
        for i, loc in enumerate(r.locators):
            _located(loc, f"reference.locators[{i}]", _LOCATOR_KEYS)
        if r.mode == "locators" and len(r.locators) < 6:
            raise ValueError(f"reference.locators: a locating scheme needs at least 6 locators (3-2-1), "
                             f"got {len(r.locators)}")
        mat = self.material
        for k in ("thickness", "E"):
            if getattr(mat, k) is not None:
                _number(getattr(mat, k), f"material.{k}", positive=True)
        if mat.nu is not None:
            _number(mat.nu, "material.nu")
            if not -1.0 < mat.nu < 0.5:
                raise ValueError(f"material.nu must lie between -1 and 0.5, got {mat.nu}")
        if not isinstance(self.fixture.points, list):
            raise ValueError("fixture.points must be a list of tables")
        for i, f in enumerate(self.fixture.points):
            _located(f, f"fixture.points[{i}]", _FIXTURE_KEYS)
            if f.get("kind", "locator") not in ("locator", "clamp"):
                raise ValueError(f"fixture.points[{i}].kind must be 'locator' or 'clamp', got {f['kind']!r}")
        if r.mode == "restrained" and len(self.fixture.points) < 6:
            raise ValueError(f"reference.mode = 'restrained' needs [fixture] points that hold the part (at least 6, "
                             f"3-2-1), got {len(self.fixture.points)}")
        names = set()
        for i, m in enumerate(self.measures):
            where = f"measures[{i}]"
            _located(m, where, _MEASURE_KEYS)
            if not isinstance(m.get("name"), str) or not m["name"]:
                raise ValueError(f"{where} needs a 'name'")
            if m["name"] in names:
                raise ValueError(f"{where}: the name '{m['name']}' is used twice")
            names.add(m["name"])
            for k in ("lsl", "usl"):
                if k not in m:
                    raise ValueError(f"measure '{m['name']}' needs '{k}' (mm)")
                _number(m[k], f"measure '{m['name']}'.{k}")
            if not m["lsl"] < m["usl"]:
                raise ValueError(f"measure '{m['name']}': need lsl < usl, got {m['lsl']} and {m['usl']}")
            if "mate" in m and (not isinstance(m["mate"], str) or not m["mate"]):
                raise ValueError(f"measure '{m['name']}': 'mate' must name a mating surface (file or builtin:NAME)")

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


def _located(spec, where, keys) -> None:
    """A locator or measure table: ``point`` or ``group``, and a ``direction``."""
    if not isinstance(spec, dict):
        raise ValueError(f"{where} must be a table")
    unknown = set(spec) - set(keys)
    if unknown:
        raise ValueError(f"{where}: unknown key '{sorted(unknown)[0]}'; valid keys: {', '.join(keys)}")
    if ("point" in spec) == ("group" in spec):
        raise ValueError(f"{where} needs one of 'point = [x, y, z]' or 'group = \"name\"'")
    if "point" in spec:
        p = spec["point"]
        if not isinstance(p, list) or len(p) != 3 or not all(_is_number(x) for x in p):
            raise ValueError(f"{where}.point must be three numbers (mm)")
        for x in p:
            _number(x, f"{where}.point")
    elif not isinstance(spec["group"], str) or not spec["group"]:
        raise ValueError(f"{where}.group must name a vertex group")
    d = spec.get("direction", "normal")
    if isinstance(d, str):
        if d not in ("normal", "x", "y", "z"):
            raise ValueError(f"{where}.direction must be 'normal', 'x', 'y', 'z' or [dx, dy, dz], got {d!r}")
    elif not (isinstance(d, list) and len(d) == 3 and all(_is_number(x) for x in d)) \
            or not all(x == x and abs(x) != float("inf") for x in d) or not any(x != 0 for x in d):
        raise ValueError(f"{where}.direction must be 'normal', 'x', 'y', 'z' or a non-zero [dx, dy, dz]")


def _check_basis(e) -> None:
    """The envelope's basis as the engine builds it: degree, knots and weights checked."""
    degree = tuple(e.degree) if isinstance(e.degree, list) else e.degree
    try:
        make_bases(tuple(e.counts), e.basis, degree, e.knots)
        check_weights(e.weights, tuple(e.counts), e.basis)
    except ValueError as exc:
        raise ValueError(f"envelope: {exc}") from None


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


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _number(x, name, minimum=None, positive=False):
    if not _is_number(x):
        raise ValueError(f"{name} must be a number, got {x!r}")
    if x != x or x in (float("inf"), float("-inf")):
        raise ValueError(f"{name} must be finite, got {x!r}")
    if positive and not x > 0:
        raise ValueError(f"{name} must be > 0, got {x!r}")
    if minimum is not None and x < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {x!r}")


def _integer(x, name, minimum=None):
    if not isinstance(x, int) or isinstance(x, bool):
        raise ValueError(f"{name} must be an integer, got {x!r}")
    if minimum is not None and x < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {x!r}")


def _int_list(x, name, n, minimum=None):
    if not isinstance(x, (list, tuple)) or len(x) != n:
        raise ValueError(f"{name} must be a list of {n} integers, got {x!r}")
    for v in x:
        _integer(v, name, minimum)


def _choice(x, name, options):
    if x not in options:
        raise ValueError(f"{name} must be one of {', '.join(options)}; got {x!r}")
