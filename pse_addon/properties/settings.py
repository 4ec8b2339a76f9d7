"""The panel's properties (``object.pse``).

Study settings are views of the part's stored configuration
(:mod:`config_store`), through get / set functions: the configuration is
the only copy, kept whole and exact, whatever the widgets can show. Display
options and a few results for fast drawing are ordinary properties.
"""

from __future__ import annotations

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    IntVectorProperty,
    PointerProperty,
    StringProperty,
)

from ... import core
from . import config_store as cs
from .located import PSE_FixturePoint, PSE_Locator, PSE_Measure

DEFAULTS = core.StudyConfig()


def _update_exaggeration(self, context):
    from ..scene import heatmap, legend, net
    obj = self.id_data
    if obj is not None and obj.type == "MESH":
        heatmap.set_exaggeration(obj, self.exaggeration)
        net.set_exaggeration(obj, self.exaggeration)
        info = legend.load_info(obj)
        if info is not None:
            info["exaggeration"] = float(self.exaggeration)
            legend.store_info(obj, info)
            legend.refresh(obj)


def _update_ghost(self, context):
    from ..scene import ghost
    obj = self.id_data
    if obj is not None and obj.type == "MESH":
        ghost.set_visible(obj, self.show_ghost)


def _update_timeline_state(self, context):
    from ..scene import variants as bridge_variants
    obj = self.id_data
    if obj is not None and obj.type == "MESH":
        bridge_variants.show_state(obj, self.timeline_state)


def _update_heatmap(self, context):
    from ..scene import heatmap, legend
    obj = self.id_data
    if obj is not None and obj.type == "MESH":
        heatmap.show(obj, self.heatmap)
        legend.refresh(obj, self.heatmap)


# ------------------------------------------------------------ bound properties
def _float(section, key, default, **kw):
    def get(self):
        v = cs.get(self.id_data, section, key)
        return float(default if v is None else v)

    def set(self, value):
        cs.put(self.id_data, section, key, cs.float_from_widget(value))
    return FloatProperty(get=get, set=set, **kw)


def _int(section, key, **kw):
    def get(self):
        return int(cs.get(self.id_data, section, key))

    def set(self, value):
        cs.put(self.id_data, section, key, int(value))
    return IntProperty(get=get, set=set, **kw)


def _enum(section, key, items, **kw):
    ids = [i[0] for i in items]

    def get(self):
        v = cs.get(self.id_data, section, key)
        return ids.index(v) if v in ids else 0

    def set(self, value):
        cs.put(self.id_data, section, key, ids[value])
    return EnumProperty(items=items, get=get, set=set, **kw)


def _limits_of(t: dict) -> tuple:
    """(lower, upper) of a tolerance or region dict as given (defaults where missing)."""
    try:
        if t.get("lower") is not None:
            return float(t["lower"]), float(t["upper"])
        if t.get("profile") is not None:
            return -0.5 * float(t["profile"]), 0.5 * float(t["profile"])
        limit = float(t["limit"]) if t.get("limit") is not None else core.study.config.DEFAULT_LIMIT
        return -limit, limit
    except (TypeError, ValueError):
        return -core.study.config.DEFAULT_LIMIT, core.study.config.DEFAULT_LIMIT


def _half_width(t: dict) -> float:
    lo, up = _limits_of(t)
    h = min(up, -lo)
    return h if h > 0 else core.study.config.DEFAULT_LIMIT


_TOLERANCE_KINDS = [("LIMIT", "Limit", "|d| <= limit along the normal"),
                    ("PROFILE", "Profile zone", "ISO 1101 profile zone of total width w: |d| <= w/2"),
                    ("LOWER_UPPER", "Lower / upper", "Unequal limits lower <= d <= upper")]


def _kind_of(t: dict) -> str:
    return "LOWER_UPPER" if t.get("lower") is not None else "PROFILE" if t.get("profile") is not None else "LIMIT"


def _with_kind(t: dict, kind: str, keep: float) -> dict:
    """``t`` changed to another kind of limit with the same half-width ``keep`` (mm)."""
    out = {k: v for k, v in t.items() if k not in ("limit", "profile", "lower", "upper")}
    if kind == "LIMIT":
        out["limit"] = keep
    elif kind == "PROFILE":
        out["profile"] = 2 * keep
    elif kind == "LOWER_UPPER":
        out["lower"], out["upper"] = -keep, keep
    return out


def _tolerance_kind_get(self):
    return [k[0] for k in _TOLERANCE_KINDS].index(_kind_of(cs.raw(self.id_data)["tolerance"]))


def _tolerance_kind_set(self, value):
    data = cs.raw(self.id_data)
    t = data["tolerance"]
    kind = _TOLERANCE_KINDS[value][0]
    if kind == _kind_of(t):
        return
    new = _with_kind(t, kind, _half_width(t))
    for k in ("limit", "profile", "lower", "upper"):
        new.setdefault(k, None)
    data["tolerance"] = new
    cs.write(self.id_data, data)


def _counts_get(self):
    return [int(c) for c in cs.get(self.id_data, "envelope", "counts")]


def _counts_set(self, value):
    cs.put(self.id_data, "envelope", "counts", [int(c) for c in value])


def _degree_default(counts):
    return [min(3, max(1, int(c) - 1)) for c in counts]


def _degree_get(self):
    e = cs.raw(self.id_data)["envelope"]
    d = e.get("degree")
    if d is None:
        return _degree_default(e["counts"])
    return [int(x) for x in d] if isinstance(d, list) else [int(d)] * 3


def _degree_set(self, value):
    cs.put(self.id_data, "envelope", "degree", [int(x) for x in value])


def _degree_custom_get(self):
    return cs.get(self.id_data, "envelope", "degree") is not None


def _degree_custom_set(self, value):
    e = cs.raw(self.id_data)["envelope"]
    cs.put(self.id_data, "envelope", "degree", _degree_default(e["counts"]) if value else None)


def _use_target_get(self):
    return cs.get(self.id_data, "sampling", "target_yield") is not None


def _use_target_set(self, value):
    if value != _use_target_get(self):
        cs.put(self.id_data, "sampling", "target_yield", 0.9973 if value else None)


def _top_string(key, **kw):
    """A view of a top-level string of the configuration (name, description)."""
    def get(self):
        return cs.raw(self.id_data)[key]

    def set(self, value):
        data = cs.raw(self.id_data)
        data[key] = value
        cs.write(self.id_data, data)
    return StringProperty(get=get, set=set, **kw)


# ------------------------------------------------------------ regions (views of the list)
_REGION_KINDS = _TOLERANCE_KINDS + [("EXCLUDE", "Excluded", "No requirement in this region")]


def _region_index(item) -> int:
    return int(item.path_from_id().rsplit("[", 1)[1].rstrip("]"))


def _region_entry(item):
    data = cs.raw(item.id_data)
    entries = cs.region_entries(data)
    i = _region_index(item)
    return data, entries, i, (entries[i] if i < len(entries) else {"group": "", "kind": "LIMIT", "limit": 0.5})


def _region_update(item, change) -> None:
    data, entries, i, entry = _region_entry(item)
    if i >= len(entries):
        return
    entries[i] = change(dict(entry))
    cs.set_region_entries(data, entries)
    cs.write(item.id_data, data)


def _region_float(key, default):
    def get(self):
        v = _region_entry(self)[3].get(key)
        if v is None:
            lo, up = _limits_of(_region_entry(self)[3])
            v = {"limit": up, "profile": up - lo, "lower": lo, "upper": up}.get(key, default)
        return float(v)

    def set(self, value):
        _region_update(self, lambda e: {**e, key: cs.float_from_widget(value)})
    return get, set


def _region_group_get(self):
    return _region_entry(self)[3].get("group", "")


def _region_group_set(self, value):
    _region_update(self, lambda e: {**e, "group": value})


def _region_kind_get(self):
    return [k[0] for k in _REGION_KINDS].index(_region_entry(self)[3]["kind"])


def _region_kind_set(self, value):
    kind = _REGION_KINDS[value][0]

    def change(e):
        if e["kind"] == kind:
            return e
        keep = _half_width(e) if e["kind"] != "EXCLUDE" else _half_width(cs.raw(self.id_data)["tolerance"])
        return {**_with_kind(e, kind, keep), "kind": kind, "group": e["group"]}
    _region_update(self, change)


class PSE_Region(bpy.types.PropertyGroup):
    """A vertex group with its own limits (or excluded): a view of one entry of the tolerance regions."""

    group: StringProperty(name="Vertex group", description="Vertex group of the region",
                          get=_region_group_get, set=_region_group_set)
    kind: EnumProperty(name="Kind", items=_REGION_KINDS, get=_region_kind_get, set=_region_kind_set,
                       description="How this region's limits are given")
    limit: FloatProperty(name="Limit", description="|d| <= limit in this region, mm", precision=3,
                         soft_min=0.0, soft_max=10.0, get=_region_float("limit", 0.5)[0],
                         set=_region_float("limit", 0.5)[1])
    profile: FloatProperty(name="Zone", description="ISO 1101 profile zone width in this region, mm",
                           precision=3, soft_min=0.0, soft_max=20.0, get=_region_float("profile", 1.0)[0],
                           set=_region_float("profile", 1.0)[1])
    lower: FloatProperty(name="Lower", description="Lower limit in this region, mm", precision=3,
                         soft_min=-10.0, soft_max=0.0, get=_region_float("lower", -0.5)[0],
                         set=_region_float("lower", -0.5)[1])
    upper: FloatProperty(name="Upper", description="Upper limit in this region, mm", precision=3,
                         soft_min=0.0, soft_max=10.0, get=_region_float("upper", 0.5)[0],
                         set=_region_float("upper", 0.5)[1])


class PSE_Settings(bpy.types.PropertyGroup):
    study_name: _top_string("name", name="Study", description="Name of the study (from its preset)")
    study_description: _top_string("description", name="Description")
    # ------------------------------------------------------------ tolerance
    tolerance_kind: EnumProperty(name="Tolerance", items=_TOLERANCE_KINDS,
                                 get=_tolerance_kind_get, set=_tolerance_kind_set)
    limit: _float("tolerance", "limit", core.study.config.DEFAULT_LIMIT, name="Limit (mm)",
                  description="Symmetric limit |d| <= limit, mm", soft_min=0.0, soft_max=10.0, precision=3)
    profile: _float("tolerance", "profile", 2.0, name="Zone width (mm)",
                    description="ISO 1101 profile zone width, mm", soft_min=0.0, soft_max=20.0, precision=3)
    lower: _float("tolerance", "lower", -1.0, name="Lower (mm)", soft_min=-10.0, soft_max=0.0, precision=3)
    upper: _float("tolerance", "upper", 1.0, name="Upper (mm)", soft_min=0.0, soft_max=10.0, precision=3)
    regions: CollectionProperty(type=PSE_Region)
    region_index: IntProperty()
    # ------------------------------------------------------------ reference and measures
    reference_mode: _enum("reference", "mode", [
        ("nominal", "Nominal", "Deviations along the normal in the CAD frame (the paper)"),
        ("best_fit", "Best fit", "After removing the least-squares rigid motion (form, ISO 1101 without datums)"),
        ("locators", "Locators", "After the rigid motion that puts the part back on its locators (N-2-1)"),
        ("restrained", "Restrained", "The compliant part clamped in its fixture (CalculiX)")],
        name="Reference")
    locators: CollectionProperty(type=PSE_Locator)
    locator_index: IntProperty()
    measures: CollectionProperty(type=PSE_Measure)
    measure_index: IntProperty()
    fixture_points: CollectionProperty(type=PSE_FixturePoint)
    fixture_index: IntProperty()
    # ------------------------------------------------------------ envelope
    counts: IntVectorProperty(name="Control points", size=3, soft_min=2, soft_max=12,
                              description="Control points along u, v, w", get=_counts_get, set=_counts_set)
    basis: _enum("envelope", "basis", [("bezier", "Bezier", "Bernstein polynomials of degree count - 1"),
                                       ("bspline", "B-spline", "Clamped B-splines: local control"),
                                       ("nurbs", "NURBS", "B-splines with control weights")], name="Basis")
    degree_custom: BoolProperty(name="Set degree", get=_degree_custom_get, set=_degree_custom_set,
                                description="Give the B-spline degree (default: min(3, count - 1) per axis)")
    degree: IntVectorProperty(name="Degree", size=3, soft_min=1, soft_max=5, get=_degree_get, set=_degree_set,
                              description="B-spline degree along u, v, w")
    frame: _enum("envelope", "frame", [("aabb", "Bounding box", "The part's axis-aligned box (paper eq. 9)"),
                                       ("oriented", "Principal axes", "A box along the part's principal axes")],
                 name="Frame")
    padding: _float("envelope", "padding", DEFAULTS.envelope.padding, name="Padding", soft_min=0.0,
                    soft_max=0.5, precision=3,
                    description="Each face moved outward by this fraction of the largest side")
    # ------------------------------------------------------------ zones
    mode: _enum("zones", "mode", [("worst_case", "Worst case", "Every displacement inside the zones conforms"),
                                  ("statistical", "Statistical", "P(|d| <= t) >= 2 Phi(eta) - 1 at every point")],
                name="Mode")
    eta: _float("zones", "eta", DEFAULTS.zones.eta, name="Eta", soft_min=0.5, soft_max=6.0,
                description="Reliability coefficient: sampling sigma = radius / eta")
    objective: _enum("zones", "objective", [("max_volume", "Max volume", "Maximize the product of the radii"),
                                            ("uniform", "Uniform", "One radius for all"),
                                            ("max_min", "Max min", "Maximize the smallest radius")],
                     name="Objective")
    max_radius: _float("zones", "max_radius", DEFAULTS.zones.max_radius, name="Max radius (mm)", soft_min=0.0,
                       soft_max=100.0, description="Cap on every radius, mm (0: no cap)")
    influence_groups: BoolProperty(name="Influence vertex groups", default=True,
                                   description="A vertex group per control point with its weights (Weight Paint)")
    # ------------------------------------------------------------ variants
    samples: _int("sampling", "samples", name="Samples (Q)", soft_min=1, soft_max=100000,
                  description="Variants analysed")
    variants: _int("sampling", "variants", name="Variants (K)", soft_min=0, soft_max=1000,
                   description="Variants kept as shape keys (frame f shows variant f)")
    sampling: _enum("sampling", "method", [("gaussian", "Gaussian", "sigma = r / eta"),
                                           ("uniform", "Uniform", "Uniform in the ball"),
                                           ("sobol", "Sobol", "Scrambled Sobol points"),
                                           ("learned", "Learned", "From a batch of measured parts: the preset's "
                                            "sampling.model (cli.py learn)")], name="Sampling")
    seed: _int("sampling", "seed", name="Seed", soft_min=0)
    use_target_yield: BoolProperty(name="Calibrate", get=_use_target_get, set=_use_target_set,
                                   description="Scale the radii to a part-level yield")
    target_yield: _float("sampling", "target_yield", 0.9973, name="Target yield", soft_min=0.5,
                         soft_max=0.999999, precision=4)
    correlation_length: _float("sampling", "correlation_length", 0.0, name="Correlation (mm)", soft_min=0.0,
                               description="Spatial correlation length between control points, mm")
    # ------------------------------------------------------------ analysis
    heatmap: EnumProperty(name="Heat map", default="DEVIATION", update=_update_heatmap,
                          items=[("DEVIATION", "Deviation", "Deviation / limit of the variant on screen"),
                                 ("RISK", "Risk", "Probability of leaving the tolerance"),
                                 ("STD", "Std", "Standard deviation / limit"),
                                 ("NONE", "None", "Leave the active colour attribute alone")])
    exaggeration: FloatProperty(name="Exaggeration", default=1.0, min=0.0, soft_max=500.0, precision=1,
                                update=_update_exaggeration,
                                description="Display scale of the variation: the part shows nominal + F (variant - "
                                            "nominal); shape keys, results and statistics stay true (F = 1)")
    show_ghost: BoolProperty(name="Nominal ghost", default=True, update=_update_ghost,
                             description="Show the nominal part as a wireframe beside the (exaggerated) variant")
    timeline_state: EnumProperty(name="Show", default="RESTRAINED", update=_update_timeline_state,
                                 items=[("RESTRAINED", "Restrained", "The variants as clamped in their fixture"),
                                        ("FREE", "Free", "The variants in their free state")],
                                 description="Which shapes of a restrained study the timeline plays")
    operations_to_limit: BoolProperty(name="To the limit", default=False,
                                      description="Operation variants go to where the part reaches its tolerance "
                                                  "(rho = 1) instead of the largest amplitude inside every zone")
    # ------------------------------------------------------------ results (display)
    has_zones: BoolProperty(default=False)
    editing: BoolProperty(default=False, description="The control net is being edited (Edit Control Net)")
    edit_rho: FloatProperty(name="Edit rho", default=0.0, precision=3,
                            description="Largest deviation / limit of the edited shape")
    edit_inside: BoolProperty(name="Inside zones", default=True,
                              description="Every moved control point is inside its influence zone")
    has_variants: BoolProperty(default=False)
    radius_min: FloatProperty(default=0.0)
    radius_mean: FloatProperty(default=0.0)
    radius_max: FloatProperty(default=0.0)
    yield_value: FloatProperty(default=0.0)
    yield_lo: FloatProperty(default=0.0)
    yield_hi: FloatProperty(default=0.0)
    calibration_factor: FloatProperty(default=1.0)
    last_message: StringProperty(default="")


CLASSES = (PSE_Region, PSE_Locator, PSE_Measure, PSE_FixturePoint, PSE_Settings)


def register():
    bpy.types.Object.pse = PointerProperty(type=PSE_Settings)


def unregister():
    del bpy.types.Object.pse
