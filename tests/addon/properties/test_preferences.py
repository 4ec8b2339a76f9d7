"""Add-on preferences: the CalculiX executable, the engine's threads, the
exaggeration of new studies and the default folder, each read where it applies."""

import blender_env
import bpy
import pytest
from addon_helpers import ext
from recording_layout import RecordingLayout

core = ext("core")
runner = ext("pse_addon.runner")
config_store = ext("pse_addon.properties.config_store")


@pytest.fixture
def prefs():
    p = bpy.context.preferences.addons[blender_env.MODULE].preferences
    saved = (p.ccx_path, p.threads, p.exaggeration, p.default_folder)
    yield p
    p.ccx_path, p.threads, p.exaggeration, p.default_folder = saved


def test_the_preferences_draw(prefs):
    class Holder:                              # ``self`` of draw(): a recording layout, the preferences' RNA
        layout = RecordingLayout()

        def __getattr__(self, name):
            return getattr(prefs, name)
    holder = Holder()
    type(prefs).draw(holder, bpy.context)
    assert [n for k, n in holder.layout.calls if k == "prop"] == ["ccx_path", "threads", "exaggeration",
                                                                   "default_folder"]


def test_threads_limit_the_engine_while_it_computes(part, prefs):
    if not core.runtime.threads.available() or core.runtime.threads.blas_threads() is None:
        pytest.skip("threadpoolctl or a BLAS library it knows is missing")
    before = core.runtime.threads.blas_threads()
    prefs.threads = 1
    inputs = runner.study_inputs(bpy.context, part, config_store.config_of(part))
    assert inputs.threads == 1
    seen = []
    runner.compute_study(inputs, progress=lambda phase, fraction, detail=None: seen.append(core.runtime.threads.blas_threads()))
    assert seen and set(seen) == {1}
    assert core.runtime.threads.blas_threads() == before                 # put back afterwards
    prefs.threads = 0
    assert runner.study_inputs(bpy.context, part, config_store.config_of(part)).threads is None
    assert core.runtime.threads.solver_threads(3) == "3" and int(core.runtime.threads.solver_threads(None)) >= 1


def test_new_studies_use_the_preferred_exaggeration(part, prefs):
    prefs.exaggeration = 7.0
    assert bpy.ops.pse.variants_generate() == {"FINISHED"}
    assert part.pse.exaggeration == pytest.approx(7.0)
    assert ext("pse_addon.scene.heatmap").exaggeration(part) == pytest.approx(7.0)
    prefs.exaggeration = 0.0                                     # automatic again
    assert bpy.ops.pse.variants_generate() == {"FINISHED"}
    assert part.pse.exaggeration != pytest.approx(7.0)


def test_the_export_starts_in_the_default_folder(prefs, tmp_path):
    export = ext("pse_addon.operators.export")
    prefs.default_folder = str(tmp_path)
    assert export.default_directory() == str(tmp_path)
    prefs.default_folder = ""
    assert export.default_directory() == ""                      # an unsaved file: no folder of its own
