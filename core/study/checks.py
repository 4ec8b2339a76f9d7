"""The checks of a study's settings, one per section of the preset (:meth:`StudyConfig.validate`
calls them in the preset's order). Each raises ``ValueError`` naming the first bad value and the key
it was given under, so that a user's setting is never taken as another.
"""

from __future__ import annotations

from pathlib import Path

from ..analysis.cluster import SchedulerError, check_address
from ..envelope.basis import BASES
from ..envelope.volume import check_weights, make_bases
from ..reference.datums import MODES as REFERENCE_MODES
from ..sampling.sampler import DISTRIBUTIONS, METHODS
from ..zones.radii import MODES, OBJECTIVES, resolve_frozen

#: The keys a measure, a locator and a fixture point may have.
MEASURE_KEYS = ("name", "point", "group", "direction", "lsl", "usl", "mate")
LOCATOR_KEYS = ("name", "point", "group", "direction")
FIXTURE_KEYS = ("name", "point", "group", "direction", "kind")


def check_compute(c) -> None:
    sched = c.scheduler
    if sched is None:
        return
    try:
        if not isinstance(sched, str):
            raise SchedulerError(sched)
        check_address(sched)
    except SchedulerError:
        raise ValueError(f"compute.scheduler must be a Dask scheduler address such as "
                         f"'tcp://host:8786', got {sched!r}") from None


def check_envelope(e) -> None:
    int_list(e.counts, "envelope.counts", 3, minimum=2)
    choice(e.basis, "envelope.basis", BASES)
    if e.degree is not None:
        if isinstance(e.degree, list):
            int_list(e.degree, "envelope.degree", 3, minimum=1)
        else:
            integer(e.degree, "envelope.degree", minimum=1)
    if e.knots is not None and (not isinstance(e.knots, list) or len(e.knots) != 3
                                or not all(isinstance(k, list) and all(is_number(x) for x in k)
                                           for k in e.knots)):
        raise ValueError("envelope.knots must be a list of three knot lists of numbers (u, v, w)")
    if e.weights is not None and (not isinstance(e.weights, list) or not all(is_number(x) for x in e.weights)):
        raise ValueError("envelope.weights must be a list of numbers (one per control point)")
    choice(e.frame, "envelope.frame", ("aabb", "oriented"))
    number(e.padding, "envelope.padding", minimum=0.0)
    _check_basis(e)


def _check_basis(e) -> None:
    """The envelope's basis as the engine builds it: degree, knots and weights checked."""
    degree = tuple(e.degree) if isinstance(e.degree, list) else e.degree
    try:
        make_bases(tuple(e.counts), e.basis, degree, e.knots)
        check_weights(e.weights, tuple(e.counts), e.basis)
    except ValueError as exc:
        raise ValueError(f"envelope: {exc}") from None


def check_tolerance(t) -> None:
    if t.limit is not None:
        number(t.limit, "tolerance.limit", positive=True)
    if t.profile is not None:
        number(t.profile, "tolerance.profile", positive=True)
    if (t.lower is None) != (t.upper is None):
        raise ValueError("tolerance.lower and tolerance.upper must be given together")
    if t.lower is not None:
        number(t.lower, "tolerance.lower")
        number(t.upper, "tolerance.upper")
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
        _check_region(i, reg)
    if not isinstance(t.exclude, list) or not all(isinstance(x, str) for x in t.exclude):
        raise ValueError("tolerance.exclude must be a list of group names")


def _check_region(i: int, reg) -> None:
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
            number(reg[k], f"tolerance.regions[{i}].{k}", positive=True)
    if "lower" in reg:
        number(reg["lower"], f"tolerance.regions[{i}].lower")
        number(reg["upper"], f"tolerance.regions[{i}].upper")
        if reg["lower"] >= 0 or reg["upper"] <= 0:
            raise ValueError(f"tolerance.regions[{i}] ('{reg['group']}'): need lower < 0 < upper, "
                             f"got lower={reg['lower']}, upper={reg['upper']}")


def check_zones(z, e) -> None:
    choice(z.mode, "zones.mode", MODES)
    number(z.eta, "zones.eta", positive=True)
    choice(z.objective, "zones.objective", OBJECTIVES)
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
    number(z.max_radius, "zones.max_radius", minimum=0.0)
    if z.sample_points is not None:
        integer(z.sample_points, "zones.sample_points", minimum=1)


def check_sampling(s) -> None:
    choice(s.method, "sampling.method", METHODS + ("learned",))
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
        choice(s.distribution, "sampling.distribution", DISTRIBUTIONS)
        if s.method != "sobol" and s.distribution != s.method:
            raise ValueError("sampling.distribution applies to method = 'sobol' only")
    if s.truncate is not None and not isinstance(s.truncate, bool):
        raise ValueError("sampling.truncate must be true or false")
    integer(s.samples, "sampling.samples", minimum=1)
    integer(s.variants, "sampling.variants", minimum=0)
    if s.variants > s.samples:
        raise ValueError(f"sampling.variants ({s.variants}) cannot exceed sampling.samples ({s.samples})")
    integer(s.seed, "sampling.seed", minimum=0)
    if s.target_yield is not None:
        number(s.target_yield, "sampling.target_yield")
        if not 0 < s.target_yield < 1:
            raise ValueError(f"sampling.target_yield must lie strictly between 0 and 1, got {s.target_yield}")
    number(s.correlation_length, "sampling.correlation_length", minimum=0.0)
    integer(s.chunk, "sampling.chunk", minimum=1)


def check_reference(r) -> None:
    choice(r.mode, "reference.mode", REFERENCE_MODES)
    if not isinstance(r.locators, list):
        raise ValueError("reference.locators must be a list of tables")
    for i, loc in enumerate(r.locators):
        located(loc, f"reference.locators[{i}]", LOCATOR_KEYS)
    if r.mode == "locators" and len(r.locators) < 6:
        raise ValueError(f"reference.locators: a locating scheme needs at least 6 locators (3-2-1), "
                         f"got {len(r.locators)}")


def check_material(mat) -> None:
    for k in ("thickness", "E"):
        if getattr(mat, k) is not None:
            number(getattr(mat, k), f"material.{k}", positive=True)
    if mat.nu is not None:
        number(mat.nu, "material.nu")
        if not -1.0 < mat.nu < 0.5:
            raise ValueError(f"material.nu must lie between -1 and 0.5, got {mat.nu}")


def check_fixture(fixture, r) -> None:
    if not isinstance(fixture.points, list):
        raise ValueError("fixture.points must be a list of tables")
    for i, f in enumerate(fixture.points):
        located(f, f"fixture.points[{i}]", FIXTURE_KEYS)
        if f.get("kind", "locator") not in ("locator", "clamp"):
            raise ValueError(f"fixture.points[{i}].kind must be 'locator' or 'clamp', got {f['kind']!r}")
    if r.mode == "restrained" and len(fixture.points) < 6:
        raise ValueError(f"reference.mode = 'restrained' needs [fixture] points that hold the part (at least 6, "
                         f"3-2-1), got {len(fixture.points)}")


def check_measures(measures) -> None:
    names = set()
    for i, m in enumerate(measures):
        where = f"measures[{i}]"
        located(m, where, MEASURE_KEYS)
        if not isinstance(m.get("name"), str) or not m["name"]:
            raise ValueError(f"{where} needs a 'name'")
        if m["name"] in names:
            raise ValueError(f"{where}: the name '{m['name']}' is used twice")
        names.add(m["name"])
        for k in ("lsl", "usl"):
            if k not in m:
                raise ValueError(f"measure '{m['name']}' needs '{k}' (mm)")
            number(m[k], f"measure '{m['name']}'.{k}")
        if not m["lsl"] < m["usl"]:
            raise ValueError(f"measure '{m['name']}': need lsl < usl, got {m['lsl']} and {m['usl']}")
        if "mate" in m and (not isinstance(m["mate"], str) or not m["mate"]):
            raise ValueError(f"measure '{m['name']}': 'mate' must name a mating surface (file or builtin:NAME)")


def located(spec, where, keys) -> None:
    """A locator, fixture point or measure table: ``point`` or ``group``, and a ``direction``."""
    if not isinstance(spec, dict):
        raise ValueError(f"{where} must be a table")
    unknown = set(spec) - set(keys)
    if unknown:
        raise ValueError(f"{where}: unknown key '{sorted(unknown)[0]}'; valid keys: {', '.join(keys)}")
    if ("point" in spec) == ("group" in spec):
        raise ValueError(f"{where} needs one of 'point = [x, y, z]' or 'group = \"name\"'")
    if "point" in spec:
        p = spec["point"]
        if not isinstance(p, list) or len(p) != 3 or not all(is_number(x) for x in p):
            raise ValueError(f"{where}.point must be three numbers (mm)")
        for x in p:
            number(x, f"{where}.point")
    elif not isinstance(spec["group"], str) or not spec["group"]:
        raise ValueError(f"{where}.group must name a vertex group")
    d = spec.get("direction", "normal")
    if isinstance(d, str):
        if d not in ("normal", "x", "y", "z"):
            raise ValueError(f"{where}.direction must be 'normal', 'x', 'y', 'z' or [dx, dy, dz], got {d!r}")
    elif not (isinstance(d, list) and len(d) == 3 and all(is_number(x) for x in d)) \
            or not all(x == x and abs(x) != float("inf") for x in d) or not any(x != 0 for x in d):
        raise ValueError(f"{where}.direction must be 'normal', 'x', 'y', 'z' or a non-zero [dx, dy, dz]")


def read_preset_text(path) -> str:
    """A preset's text (UTF-8; a byte-order mark, as some Windows editors write, is read past)."""
    return Path(path).read_text(encoding="utf-8-sig")


def beside_preset(source, name) -> Path:
    """A file a preset names: absolute as given, else relative to the preset's folder (the current
    folder for a preset that came from no file)."""
    path = Path(name)
    if path.is_absolute():
        return path
    return (Path(source).parent if source else Path.cwd()) / path


def is_number(x) -> bool:
    """A number that is not a bool (TOML's true is not 1)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def number(x, name, minimum=None, positive=False):
    """A finite number, positive or at least ``minimum`` where asked."""
    if not is_number(x):
        raise ValueError(f"{name} must be a number, got {x!r}")
    if x != x or x in (float("inf"), float("-inf")):
        raise ValueError(f"{name} must be finite, got {x!r}")
    if positive and not x > 0:
        raise ValueError(f"{name} must be > 0, got {x!r}")
    if minimum is not None and x < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {x!r}")


def integer(x, name, minimum=None):
    """An integer (not a bool), at least ``minimum`` where asked."""
    if not isinstance(x, int) or isinstance(x, bool):
        raise ValueError(f"{name} must be an integer, got {x!r}")
    if minimum is not None and x < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {x!r}")


def int_list(x, name, n, minimum=None):
    """A list of ``n`` integers."""
    if not isinstance(x, (list, tuple)) or len(x) != n:
        raise ValueError(f"{name} must be a list of {n} integers, got {x!r}")
    for v in x:
        integer(v, name, minimum)


def choice(x, name, options):
    """One of ``options``."""
    if x not in options:
        raise ValueError(f"{name} must be one of {', '.join(options)}; got {x!r}")
