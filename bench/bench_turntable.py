"""Blender: one turntable frame of a study on the demo part (26k vertices, K = 12 variants, the
heat map, the legend, the nominal ghost), Workbench at 640x480, as ``run`` renders it.

Floor (same run): the same part's mesh alone, with the same camera path and render settings but
no study (no heat-map modifier, legend, ghost or shape keys): what Blender itself needs for the
frame. Target: under 1 s per frame.
"""

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "addon"))
import blender_env  # noqa: E402  (isolated user folder, then bpy)
from _common import write  # noqa: E402

FRAMES = 6


def per_frame(scene, folder) -> float:
    """Best seconds per frame over two passes of FRAMES frames (the first frame of a pass included)."""
    from addon_helpers import ext
    render = ext("pse_addon.jobs.render")
    best = float("inf")
    for _ in range(2):
        t0 = time.perf_counter()
        render.render_frames(scene, folder, FRAMES)
        best = min(best, (time.perf_counter() - t0) / FRAMES)
    return best


def main():
    blender_env.install_from_repo()
    import bpy
    from addon_helpers import ext, make_part

    core = ext("core")
    render = ext("pse_addon.jobs.render")
    geometry = core.hinge_plate()
    scene = blender_env.fresh_scene()
    part = make_part(scene, geometry, samples=2000, variants=12)
    assert bpy.ops.pse.variants_generate() == {"FINISHED"}
    render.setup_turntable(scene, part, frames=36, resolution=(640, 480))
    with tempfile.TemporaryDirectory() as tmp:
        ours = per_frame(scene, Path(tmp) / "study")
        camera = scene.camera.matrix_world.copy()
        # The floor: the part's mesh alone under the same camera and render settings.
        bare = bpy.data.meshes.new("bare")
        bare.from_pydata(geometry.vertices.tolist(), [], geometry.faces.tolist())
        for obj in list(scene.objects):
            if obj.type not in ("CAMERA", "EMPTY"):
                obj.hide_render = True
        plain = bpy.data.objects.new("bare", bare)
        plain.matrix_world = part.matrix_world
        scene.collection.objects.link(plain)
        scene.display.shading.color_type = "MATERIAL"
        floor = per_frame(scene, Path(tmp) / "bare")
        assert scene.camera.matrix_world == camera
    write("turntable", {"vertices": len(geometry.vertices), "variants": 12, "resolution": [640, 480],
                        "engine": scene.render.engine, "frame_s": ours, "floor_bare_part_frame_s": floor,
                        "over_floor": ours / floor, "target_frame_s": 1.0,
                        "blender": ".".join(map(str, bpy.app.version))})


if __name__ == "__main__":
    main()
