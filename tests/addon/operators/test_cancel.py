"""Long jobs can be cancelled: the computation is separate from the scene writes,
so a job stopped through its progress callback (Esc in the modal operator) leaves the scene
exactly as it was. Tested in background mode through the same step functions, and from a worker
thread as the modal operator runs them."""

import threading
import time

import bpy
import pytest
from addon_helpers import ext, snapshot

runner = ext("pse_addon.runner")
cs = ext("pse_addon.properties.config_store")


def cancel_at(phase):
    def progress(p, fraction, detail=None):
        if p == phase:
            raise runner.Cancelled()
    return progress


@pytest.mark.parametrize("phase", ["mesh", "zones", "monte carlo", "eta table"])
def test_a_cancelled_study_leaves_the_scene_as_it_was(part, phase):
    assert bpy.ops.pse.variants_generate() == {"FINISHED"}       # an earlier study that must survive
    before = snapshot()
    inputs = runner.study_inputs(bpy.context, part, cs.config_of(part))
    with pytest.raises(runner.Cancelled):
        runner.compute_study(inputs, cancel_at(phase))
    assert snapshot() == before


def test_cancelled_zones_leave_the_scene_as_it_was(part):
    before = snapshot()
    geo = ext("pse_addon.scene.mesh").read_part(part, bpy.context.evaluated_depsgraph_get(), bpy.context.scene)
    with pytest.raises(runner.Cancelled):
        runner.solve_zones(geo, cs.config_of(part), cancel_at("zones"))
    assert snapshot() == before


def test_a_worker_thread_stops_soon_after_the_cancel(part):
    part.pse.samples = 400_000                                      # long enough to cancel midway
    inputs = runner.study_inputs(bpy.context, part, cs.config_of(part))
    cancel, outcome = threading.Event(), {}

    def progress(phase, fraction, detail=None):
        outcome.setdefault("started", phase)
        if cancel.is_set():
            raise runner.Cancelled()

    def work():
        try:
            runner.compute_study(inputs, progress)
        except BaseException as exc:
            outcome["error"] = exc
    worker = threading.Thread(target=work)
    before = snapshot()
    worker.start()
    while "started" not in outcome:
        time.sleep(0.01)
    cancel.set()
    t0 = time.perf_counter()
    worker.join(timeout=60)
    assert not worker.is_alive() and isinstance(outcome.get("error"), runner.Cancelled)
    assert time.perf_counter() - t0 < 30
    assert snapshot() == before
