"""Operators ``bpy.ops.pse.*``: each has a poll, undo, progress for long work,
and turns a user error into a clear report (never a traceback)."""

from __future__ import annotations

import tomllib
import traceback

import bpy
import numpy as np
from bpy.props import BoolProperty, StringProperty

from .. import core
from . import bridge_lattice, bridge_zones, names, presets, runner, store


class _PSEOperator:
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        progress = runner.Progress(context)
        try:
            return self.run(context, progress)
        except ValueError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        except Exception as exc:  # an internal error: say so, keep the details in the console
            traceback.print_exc()
            self.report({"ERROR"}, f"internal error ({type(exc).__name__}): {exc}")
            return {"CANCELLED"}
        finally:
            progress.end()

    def note(self, messages):
        for m in messages:
            self.report({"WARNING"}, m)


def _mesh_poll(context):
    obj = context.active_object
    return obj is not None and obj.type == "MESH" and obj.mode == "OBJECT"


class PSE_OT_envelope_create(_PSEOperator, bpy.types.Operator):
    """Embed the active mesh in a space envelope (a lattice) with the study settings"""

    bl_idname = "pse.envelope_create"
    bl_label = "Create Envelope"

    @classmethod
    def poll(cls, context):
        return _mesh_poll(context)

    def run(self, context, progress):
        part = runner.part_from_context(context)
        lattice, env, notes = runner.create_envelope(context, part)
        self.note(notes)
        self.report({"INFO"}, f"envelope {env.counts[0]}x{env.counts[1]}x{env.counts[2]} {env.basis}, "
                              f"{' x '.join(f'{x:.1f}' for x in env.size)} mm")
        return {"FINISHED"}


class PSE_OT_zones_compute(_PSEOperator, bpy.types.Operator):
    """Turn the tolerance into an influence radius per control point"""

    bl_idname = "pse.zones_compute"
    bl_label = "Compute Zones"

    @classmethod
    def poll(cls, context):
        return _mesh_poll(context)

    def run(self, context, progress):
        part = runner.part_from_context(context)
        zones, notes = runner.compute_zones(context, part, progress)
        self.note(notes)
        s = zones.stats()
        self.report({"INFO"}, f"radii {s['min']:.3f} .. {s['max']:.3f} mm (mean {s['mean']:.3f}), {zones.status}")
        return {"FINISHED"}


class PSE_OT_variants_generate(_PSEOperator, bpy.types.Operator):
    """Analyse Q variants and keep K on the timeline (frame f shows variant f)"""

    bl_idname = "pse.variants_generate"
    bl_label = "Generate Variants"

    @classmethod
    def poll(cls, context):
        return _mesh_poll(context)

    def run(self, context, progress):
        part = runner.part_from_context(context)
        result, notes = runner.generate_variants(context, part, progress)
        self.note(notes)
        lo, hi = result.mc.yield_ci()
        self.report({"INFO"}, f"{len(result.displacements)} variants on frames 1-{len(result.displacements)}; "
                              f"part-level yield {100 * result.mc.yield_:.2f}% (95% CI {100 * lo:.2f}-{100 * hi:.2f}%)")
        return {"FINISHED"}


def _envelope_edit_poll(context):
    obj = context.active_object
    return (obj is not None and obj.type == "LATTICE" and obj.mode == "EDIT"
            and obj.parent is not None and obj.name == names.lattice_name(obj.parent.name))


class _FreezeBase(_PSEOperator):
    freeze = True

    @classmethod
    def poll(cls, context):
        return _envelope_edit_poll(context)

    def run(self, context, progress):
        lattice = context.active_object
        part = lattice.parent
        lattice.update_from_editmode()
        counts = (lattice.data.points_u, lattice.data.points_v, lattice.data.points_w)
        picked = bridge_lattice.selected_points(lattice, counts)
        if not len(picked):
            raise ValueError("select lattice points in Edit Mode first")
        g = int(np.prod(counts))
        raw = part.get(names.FROZEN)
        mask = np.asarray(list(raw), dtype=bool) if raw is not None and len(raw) == g else np.zeros(g, bool)
        mask[picked] = self.freeze
        if mask.all():
            raise ValueError("that would freeze every control point: nothing could move")
        store.set_frozen(part, counts, mask)
        results = store.load_results(part)
        if results is not None and bridge_zones.find_zones(part) is not None:
            radii = np.where(mask, 0.0, results["radii"])
            env = results["envelope"]
            bridge_zones.write_zones(part, env.control_points(), radii, mask, results["mm_per_unit"])
        verb = "frozen" if self.freeze else "unfrozen"
        self.report({"INFO"}, f"{len(picked)} control points {verb} ({int(mask.sum())} frozen in all); "
                              "recompute the zones to use them")
        return {"FINISHED"}


class PSE_OT_points_freeze(_FreezeBase, bpy.types.Operator):
    """Freeze the selected envelope points: they will not move (local variation)"""

    bl_idname = "pse.points_freeze"
    bl_label = "Freeze Points"
    freeze = True


class PSE_OT_points_unfreeze(_FreezeBase, bpy.types.Operator):
    """Let the selected envelope points move again"""

    bl_idname = "pse.points_unfreeze"
    bl_label = "Unfreeze Points"
    freeze = False


class PSE_OT_preset_apply(_PSEOperator, bpy.types.Operator):
    """Load study settings from a preset"""

    bl_idname = "pse.preset_apply"
    bl_label = "Apply Preset"

    filepath: StringProperty(name="Preset", subtype="FILE_PATH")

    @classmethod
    def poll(cls, context):
        return _mesh_poll(context)

    def run(self, context, progress):
        part = runner.part_from_context(context)
        cfg = core.StudyConfig.from_toml(self.filepath)
        frozen = presets.apply_config(part.pse, cfg)
        counts = tuple(part.pse.counts)
        mask = core.resolve_frozen([tuple(f) if isinstance(f, list) else f for f in frozen] or None, counts)
        store.set_frozen(part, counts, mask)
        self.report({"INFO"}, f"preset '{cfg.name}' applied")
        return {"FINISHED"}


class PSE_OT_preset_save(_PSEOperator, bpy.types.Operator):
    """Save the current study settings as a preset of your own"""

    bl_idname = "pse.preset_save"
    bl_label = "Save Preset"

    name: StringProperty(name="Name", default="my_preset")
    overwrite: BoolProperty(name="Overwrite", default=False)

    @classmethod
    def poll(cls, context):
        return _mesh_poll(context)

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def run(self, context, progress):
        part = runner.part_from_context(context)
        safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in self.name.strip())
        if not safe:
            raise ValueError("give the preset a name")
        path = presets.user_dir(create=True) / f"{safe}.toml"
        if path.exists() and not self.overwrite:
            raise ValueError(f"a preset named '{safe}' exists; tick Overwrite to replace it")
        counts = tuple(part.pse.counts)
        text = presets.to_toml(part.pse, safe, [list(f) for f in store.frozen_list(part, counts)])
        core.StudyConfig.from_dict(tomllib.loads(text))   # what we write must load back
        path.write_text(text, encoding="utf-8")
        self.report({"INFO"}, f"preset saved: {path}")
        return {"FINISHED"}


class PSE_OT_results_clear(_PSEOperator, bpy.types.Operator):
    """Remove the envelope, zones, variants and heat maps of the active part"""

    bl_idname = "pse.results_clear"
    bl_label = "Clear Results"

    @classmethod
    def poll(cls, context):
        return _mesh_poll(context)

    def run(self, context, progress):
        part = runner.part_from_context(context)
        runner.clear_results(part)
        self.report({"INFO"}, f"study results removed from '{part.name}'")
        return {"FINISHED"}


CLASSES = (PSE_OT_envelope_create, PSE_OT_zones_compute, PSE_OT_variants_generate,
           PSE_OT_points_freeze, PSE_OT_points_unfreeze, PSE_OT_preset_apply, PSE_OT_preset_save,
           PSE_OT_results_clear)
