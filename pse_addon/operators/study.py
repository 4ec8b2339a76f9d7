"""Operators ``bpy.ops.pse.*``: each has a poll, undo, progress for long work,
and turns a user error into a clear report (never a traceback)."""

from __future__ import annotations

import tomllib
import traceback

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from ... import core
from .. import names, runner, validation
from ..active import required_part
from ..progress import Progress
from ..properties import config_store, presets
from ..scene import lattice as bridge_lattice
from ..scene import store
from ..scene import zones as bridge_zones


class PSEOperator:
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        progress = Progress(context)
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


class _Background:
    """A long job with a window: the computation runs in a worker thread while a modal handler shows
    its progress (status bar and progress cursor) and Esc cancels it; the scene is written only once
    it is done, so a cancelled job leaves the scene exactly as before. In background mode (scripts,
    the command line) ``execute`` runs the same steps synchronously."""

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        try:
            part = required_part(context)
            start, self._apply = self.start(context, part)
        except ValueError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        import threading
        self._cancel, self._state, self._outcome = threading.Event(), {"phase": "starting", "fraction": 0.0}, {}

        def progress(phase, fraction, detail=None):
            if self._cancel.is_set():
                raise runner.Cancelled()
            self._state.update(phase=phase, fraction=fraction, detail=detail)

        def work():
            try:
                self._outcome["value"] = start(progress)
            except BaseException as exc:          # handed to the main thread, reported there
                self._outcome["error"] = exc

        self._part = part
        self._thread = threading.Thread(target=work, daemon=True)
        self._thread.start()
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.2, window=context.window)
        wm.progress_begin(0, 100)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "ESC":
            self._cancel.set()
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        s = self._state
        context.window_manager.progress_update(int(100 * s.get("fraction", 0.0)))
        if context.workspace is not None:
            context.workspace.status_text_set(f"PSE: {s.get('phase')} ({s.get('detail') or ''}) — Esc to cancel")
        if self._thread.is_alive():
            return {"RUNNING_MODAL"}
        context.window_manager.event_timer_remove(self._timer)
        context.window_manager.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)
        error = self._outcome.get("error")
        if isinstance(error, runner.Cancelled):
            self.report({"WARNING"}, f"{self.bl_label} cancelled: nothing was changed")
            return {"CANCELLED"}
        if isinstance(error, ValueError):
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        if error is not None:
            traceback.print_exception(error)
            self.report({"ERROR"}, f"internal error ({type(error).__name__}): {error}")
            return {"CANCELLED"}
        return self.finish(context, self._apply(self._outcome["value"]))


def mesh_poll(context):
    obj = context.active_object
    return obj is not None and obj.type == "MESH" and obj.mode == "OBJECT"


class PSE_OT_envelope_create(PSEOperator, bpy.types.Operator):
    """Embed the active mesh in a space envelope (a lattice) with the study settings"""

    bl_idname = "pse.envelope_create"
    bl_label = "Create Envelope"

    @classmethod
    def poll(cls, context):
        return mesh_poll(context)

    def run(self, context, progress):
        part = required_part(context)
        lattice, env, notes = runner.create_envelope(context, part, config_store.config_of(part))
        self.note(notes)
        self.report({"INFO"}, f"envelope {env.counts[0]}x{env.counts[1]}x{env.counts[2]} {env.basis}, "
                              f"{' x '.join(f'{x:.1f}' for x in env.size)} mm")
        return {"FINISHED"}


class PSE_OT_zones_compute(_Background, PSEOperator, bpy.types.Operator):
    """Turn the tolerance into an influence radius per control point"""

    bl_idname = "pse.zones_compute"
    bl_label = "Compute Zones"

    allow_large: BoolProperty(name="Allow large", default=False,
                              description="Run even above the size limits (time and memory estimate)")

    @classmethod
    def poll(cls, context):
        return mesh_poll(context)

    def run(self, context, progress):
        part = required_part(context)
        return self.finish(context, runner.compute_zones(context, part, config_store.config_of(part), progress,
                                                         allow_large=self.allow_large))

    def start(self, context, part):
        geo = runner.bridge_mesh.read_part(part, context.evaluated_depsgraph_get(), context.scene)
        cfg = config_store.config_of(part)
        return (lambda progress: runner.solve_zones(geo, cfg, progress, self.allow_large),
                lambda computed: runner.apply_zones(part, geo, computed))

    def finish(self, context, done):
        zones, notes = done
        self.note(notes)
        s = zones.stats()
        self.report({"INFO"}, f"radii {s['min']:.3f} .. {s['max']:.3f} mm (mean {s['mean']:.3f}), {zones.status}")
        return {"FINISHED"}


class PSE_OT_variants_generate(_Background, PSEOperator, bpy.types.Operator):
    """Analyse Q variants and keep K on the timeline (frame f shows variant f)"""

    bl_idname = "pse.variants_generate"
    bl_label = "Generate Variants"

    allow_large: BoolProperty(name="Allow large", default=False,
                              description="Run even above the size limits (time and memory estimate)")

    @classmethod
    def poll(cls, context):
        return mesh_poll(context)

    def run(self, context, progress):
        part = required_part(context)
        return self.finish(context, runner.generate_variants(context, part, config_store.config_of(part), progress,
                                                             allow_large=self.allow_large,
                                                             exaggerate=runner.preferences_exaggeration()))

    def start(self, context, part):
        inputs = runner.study_inputs(context, part, config_store.config_of(part), self.allow_large)
        return (lambda progress: runner.compute_study(inputs, progress),
                lambda result: runner.apply_study(context, part, inputs, result, runner.preferences_exaggeration()))

    def finish(self, context, done):
        result, notes = done
        self.note(notes)
        lo, hi = result.mc.yield_ci()
        self.report({"INFO"}, f"{len(result.displacements)} variants on frames 1-{len(result.displacements)}; "
                              f"part-level yield {100 * result.mc.yield_:.2f}% (95% CI {100 * lo:.2f}-{100 * hi:.2f}%)")
        return {"FINISHED"}


def _envelope_edit_poll(context):
    obj = context.active_object
    return (obj is not None and obj.type == "LATTICE" and obj.mode == "EDIT"
            and obj.parent is not None and obj.name == names.lattice_name(obj.parent.name))


class _FreezeBase(PSEOperator):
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
        mask = config_store.set_frozen_points(part, counts, picked, self.freeze)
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


class PSE_OT_preset_apply(PSEOperator, bpy.types.Operator):
    """Load study settings from a preset"""

    bl_idname = "pse.preset_apply"
    bl_label = "Apply Preset"

    filepath: StringProperty(name="Preset", subtype="FILE_PATH")

    @classmethod
    def poll(cls, context):
        return mesh_poll(context)

    def run(self, context, progress):
        part = required_part(context)
        cfg = presets.apply_preset(part, self.filepath)
        self.report({"INFO"}, f"preset '{cfg.name}' applied")
        return {"FINISHED"}


class PSE_OT_preset_save(PSEOperator, bpy.types.Operator):
    """Save the current study settings as a preset of your own"""

    bl_idname = "pse.preset_save"
    bl_label = "Save Preset"

    name: StringProperty(name="Name", default="my_preset")
    overwrite: BoolProperty(name="Overwrite", default=False)

    @classmethod
    def poll(cls, context):
        return mesh_poll(context)

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def run(self, context, progress):
        part = required_part(context)
        safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in self.name.strip())
        if not safe:
            raise ValueError("give the preset a name")
        path = presets.user_dir(create=True) / f"{safe}.toml"
        if path.exists() and not self.overwrite:
            raise ValueError(f"a preset named '{safe}' exists; tick Overwrite to replace it")
        text = presets.preset_text(part, safe)
        core.StudyConfig.from_dict(tomllib.loads(text))   # what we write must load back
        path.write_text(text, encoding="utf-8")
        self.report({"INFO"}, f"preset saved: {path}")
        return {"FINISHED"}


class PSE_OT_measured_fit(PSEOperator, bpy.types.Operator):
    """Fit the zones to a measured part: select the measured object, then the part (active)"""

    bl_idname = "pse.measured_fit"
    bl_label = "Fit Measured Part"

    noise: FloatProperty(name="Noise (mm)", default=0.01, min=0.0, description="Measurement noise, mm")
    register: BoolProperty(name="Register", default=False,
                           description="Also find the measured part's rigid placement (a scan not aligned to the part)")

    @classmethod
    def poll(cls, context):
        return mesh_poll(context) and len(context.selected_objects) >= 2

    def run(self, context, progress):
        part = required_part(context)
        others = [o for o in context.selected_objects if o is not part and o.type == "MESH"]
        if len(others) != 1:
            raise ValueError("select exactly one measured mesh, then the part (active)")
        fit = validation.measured_fit(context, part, others[0], self.noise, self.register)
        self.report({"INFO"} if fit.captured else {"WARNING"},
                    f"{fit.verdict}: {fit.reason}; shape key {names.FIT_KEY}")
        for v in fit.violations[:3]:
            self.report({"WARNING"}, f"zone of P{''.join(map(str, v['ijk']))} exceeded: "
                                     f"{v['displacement_mm']:.3f} > {v['radius_mm']:.3f} mm")
        return {"FINISHED"}


class PSE_OT_operation_variants(PSEOperator, bpy.types.Operator):
    """Variants of a manufacturing operation (bend, twist, stretch, punch) inside the zones, on the timeline"""

    bl_idname = "pse.operation_variants"
    bl_label = "Operation Variants"

    pattern: EnumProperty(name="Operation", items=[(k, k.title(), f"{k} pattern of the control net")
                                                    for k in core.sampling.operations.PATTERNS])
    count: IntProperty(name="Variants", default=9, min=1, max=200)
    to_limit: BoolProperty(name="To the tolerance limit", default=False,
                           description="Scale to where the part reaches its tolerance (rho = 1), not to the zones")

    @classmethod
    def poll(cls, context):
        return mesh_poll(context)

    def run(self, context, progress):
        part = required_part(context)
        to_limit = self.to_limit if self.properties.is_property_set("to_limit") else part.pse.operations_to_limit
        amps, rho = validation.operation_variants(context, part, config_store.config_of(part), self.pattern, self.count,
                                              to_limit=to_limit)
        self.report({"INFO"}, f"{self.count} {self.pattern} variants on frames 1-{self.count}, amplitude up to "
                              f"{amps[-1]:.3f} mm (largest deviation {rho.max():.2f} of the limit)")
        return {"FINISHED"}


class PSE_OT_results_clear(PSEOperator, bpy.types.Operator):
    """Remove the envelope, zones, variants and heat maps of the active part"""

    bl_idname = "pse.results_clear"
    bl_label = "Clear Results"

    @classmethod
    def poll(cls, context):
        return mesh_poll(context)

    def run(self, context, progress):
        part = required_part(context)
        runner.clear_results(part, bpy.data.scenes)
        self.report({"INFO"}, f"study results removed from '{part.name}'")
        return {"FINISHED"}


CLASSES = (PSE_OT_envelope_create, PSE_OT_zones_compute, PSE_OT_variants_generate,
           PSE_OT_points_freeze, PSE_OT_points_unfreeze, PSE_OT_preset_apply, PSE_OT_preset_save,
           PSE_OT_measured_fit, PSE_OT_operation_variants, PSE_OT_results_clear)
