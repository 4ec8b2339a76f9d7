"""Study settings stored on the part (``object.pse``), in mm, and a few results
for fast drawing of the panels."""

from __future__ import annotations

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty,
                       IntProperty, IntVectorProperty, PointerProperty, StringProperty)


def _update_heatmap(self, context):
    from . import heatmap
    obj = self.id_data
    if obj is not None and obj.type == "MESH":
        heatmap.show(obj, self.heatmap)


class PSE_Region(bpy.types.PropertyGroup):
    """A vertex group with its own limit (or excluded)."""

    group: StringProperty(name="Vertex group", description="Vertex group of the region")
    limit: FloatProperty(name="Limit", description="|d| <= limit in this region", default=0.5,
                         min=0.0, soft_max=10.0, unit="NONE", precision=3)
    exclude: BoolProperty(name="Exclude", description="No requirement in this region")


class PSE_Settings(bpy.types.PropertyGroup):
    study_name: StringProperty(name="Study", default="study", description="Name of the study (from its preset)")
    study_description: StringProperty(name="Description", default="")
    # ------------------------------------------------------------ tolerance
    tolerance_kind: EnumProperty(
        name="Tolerance", default="LIMIT",
        items=[("LIMIT", "Limit", "|d| <= limit along the normal"),
               ("PROFILE", "Profile zone", "ISO 1101 profile zone of total width w: |d| <= w/2"),
               ("LOWER_UPPER", "Lower / upper", "Unequal limits lower <= d <= upper")])
    limit: FloatProperty(name="Limit (mm)", description="Symmetric limit |d| <= limit, mm",
                         default=1.0, min=0.0, soft_max=10.0, precision=3)
    profile: FloatProperty(name="Zone width (mm)", description="ISO 1101 profile zone width, mm",
                           default=2.0, min=0.0, soft_max=20.0, precision=3)
    lower: FloatProperty(name="Lower (mm)", default=-1.0, max=0.0, soft_min=-10.0, precision=3)
    upper: FloatProperty(name="Upper (mm)", default=1.0, min=0.0, soft_max=10.0, precision=3)
    regions: CollectionProperty(type=PSE_Region)
    region_index: IntProperty()
    # ------------------------------------------------------------ envelope
    counts: IntVectorProperty(name="Control points", size=3, default=(2, 3, 4), min=2, max=12,
                              description="Control points along u, v, w")
    basis: EnumProperty(name="Basis", default="bezier",
                        items=[("bezier", "Bezier", "Bernstein polynomials of degree count - 1"),
                               ("bspline", "B-spline", "Clamped uniform B-splines: local control"),
                               ("nurbs", "NURBS", "B-splines with unit control weights")])
    degree: IntVectorProperty(name="Degree", size=3, default=(2, 2, 2), min=1, max=5,
                              description="B-spline degree along u, v, w")
    frame: EnumProperty(name="Frame", default="aabb",
                        items=[("aabb", "Bounding box", "The part's axis-aligned box (paper eq. 9)"),
                               ("oriented", "Principal axes", "A box along the part's principal axes")])
    padding: FloatProperty(name="Padding", default=0.02, min=0.0, max=1.0, precision=3,
                           description="Each face moved outward by this fraction of the largest side")
    # ------------------------------------------------------------ zones
    mode: EnumProperty(name="Mode", default="worst_case",
                       items=[("worst_case", "Worst case", "Every displacement inside the zones conforms"),
                              ("statistical", "Statistical", "P(|d| <= t) >= 2 Phi(eta) - 1 at every point")])
    eta: FloatProperty(name="Eta", default=3.0, min=0.1, max=10.0,
                       description="Reliability coefficient: sampling sigma = radius / eta")
    objective: EnumProperty(name="Objective", default="max_volume",
                            items=[("max_volume", "Max volume", "Maximize the product of the radii"),
                                   ("uniform", "Uniform", "One radius for all"),
                                   ("max_min", "Max min", "Maximize the smallest radius")])
    max_radius: FloatProperty(name="Max radius (mm)", default=10.0, min=0.0, soft_max=100.0,
                              description="Cap on every radius, mm (0: no cap)")
    influence_groups: BoolProperty(name="Influence vertex groups", default=True,
                                   description="A vertex group per control point with its weights (Weight Paint)")
    # ------------------------------------------------------------ variants
    samples: IntProperty(name="Samples (Q)", default=10000, min=1, soft_max=100000,
                         description="Variants analysed")
    variants: IntProperty(name="Variants (K)", default=50, min=1, max=1000,
                          description="Variants kept as shape keys (frame f shows variant f)")
    sampling: EnumProperty(name="Sampling", default="gaussian",
                           items=[("gaussian", "Gaussian", "sigma = r / eta"),
                                  ("uniform", "Uniform", "Uniform in the ball"),
                                  ("sobol", "Sobol", "Scrambled Sobol points, Gaussian")])
    seed: IntProperty(name="Seed", default=0, min=0)
    use_target_yield: BoolProperty(name="Calibrate", default=False,
                                   description="Scale the radii to a part-level yield")
    target_yield: FloatProperty(name="Target yield", default=0.9973, min=0.5, max=0.999999, precision=4)
    correlation_length: FloatProperty(name="Correlation (mm)", default=0.0, min=0.0,
                                      description="Spatial correlation length between control points, mm")
    # ------------------------------------------------------------ analysis
    heatmap: EnumProperty(name="Heat map", default="DEVIATION", update=_update_heatmap,
                          items=[("DEVIATION", "Deviation", "Deviation / limit of the variant on screen"),
                                 ("RISK", "Risk", "Probability of leaving the tolerance"),
                                 ("STD", "Std", "Standard deviation / limit"),
                                 ("NONE", "None", "Leave the active colour attribute alone")])
    # ------------------------------------------------------------ results (display)
    has_zones: BoolProperty(default=False)
    has_variants: BoolProperty(default=False)
    radius_min: FloatProperty(default=0.0)
    radius_mean: FloatProperty(default=0.0)
    radius_max: FloatProperty(default=0.0)
    yield_value: FloatProperty(default=0.0)
    yield_lo: FloatProperty(default=0.0)
    yield_hi: FloatProperty(default=0.0)
    calibration_factor: FloatProperty(default=1.0)
    last_message: StringProperty(default="")


CLASSES = (PSE_Region, PSE_Settings)


def register():
    bpy.types.Object.pse = PointerProperty(type=PSE_Settings)


def unregister():
    del bpy.types.Object.pse
