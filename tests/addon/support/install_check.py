"""Install a built extension zip the Blender way into a fresh user folder and
run the study from the installed copy (run as a subprocess by test_install.py).

scipy may only come from the extension's own wheel: a finder refuses any
other copy (the test environment has one), so the bundled wheel is proven.

    python install_check.py ZIP
"""

import importlib.machinery
import json
import os
import sys
import tempfile
from pathlib import Path

USER = Path(tempfile.mkdtemp(prefix="pse_install_"))
os.environ["BLENDER_USER_RESOURCES"] = str(USER)
EXT_SITE = USER / "extensions" / ".local" / "lib" / f"python{sys.version_info[0]}.{sys.version_info[1]}" / "site-packages"


class OnlyBundledScipy:
    """Find ``scipy`` and ``meshio`` in the extension's site-packages only."""

    def find_spec(self, name, path=None, target=None):
        if name not in ("scipy", "meshio"):
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, [str(EXT_SITE)])
        if spec is None:
            raise ModuleNotFoundError(f"{name} is not installed from the extension's wheel")
        return spec


sys.meta_path.insert(0, OnlyBundledScipy())

import bpy  # noqa: E402


def main(zip_path):
    out = {"blender": ".".join(map(str, bpy.app.version))}
    res = bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
    out["install"] = sorted(res)
    module = "bl_ext.user_default.pse_variation"
    out["enabled"] = module in sys.modules and hasattr(bpy.types.Object, "pse")
    import scipy
    out["scipy"] = scipy.__file__
    out["scipy_bundled"] = Path(scipy.__file__).resolve().is_relative_to(EXT_SITE.resolve())
    import meshio
    out["meshio"] = meshio.__file__
    out["meshio_bundled"] = Path(meshio.__file__).resolve().is_relative_to(EXT_SITE.resolve())
    core = sys.modules[f"{module}.core"]
    out["core"] = core.__file__
    out["core_installed"] = Path(core.__file__).resolve().is_relative_to(USER.resolve())
    native = sys.modules[f"{module}.core.native"] if f"{module}.core.native" in sys.modules else \
        __import__(f"{module}.core.native", fromlist=["x"])
    out["fold"] = native.describe()
    lib = native.library_path()
    out["fold_installed"] = lib is not None and lib.resolve().is_relative_to(USER.resolve())
    bm = __import__(f"{module}.pse_addon.scene.mesh", fromlist=["x"])
    scene = bpy.context.scene
    scene.unit_settings.scale_length = 0.001
    part = core.hinge_plate(spacing=3.0)
    obj = bm.create_part_object("hinge", part.vertices, part.faces, scene, part.groups)
    bpy.context.view_layer.objects.active = obj
    obj.pse.samples, obj.pse.variants = 500, 4
    out["zones"] = sorted(bpy.ops.pse.zones_compute())
    out["variants"] = sorted(bpy.ops.pse.variants_generate())
    out["keys"] = len(obj.data.shape_keys.key_blocks)
    out["yield"] = obj.pse.yield_value
    print("RESULT" + json.dumps(out), flush=True)


if __name__ == "__main__":
    main(sys.argv[1])
