"""Drag and drop and File > Import: file handlers for CAE decks, scans and
presets, and ImportHelper operators that run directly when a file is dropped."""

import bpy
import numpy as np
import pytest
from addon_helpers import ROOT, ext
from mesh_files import bdf_deck
from parts import grid_sheet

core = ext("core")


def test_file_handlers_route_each_kind_of_file():
    handlers = {"PSE_FH_cae": ("pse.import_cae", {".inp", ".bdf", ".nas"}),
                "PSE_FH_scan": ("pse.import_scan", {".xyz", ".csv", ".npy"}),
                "PSE_FH_preset": ("pse.preset_apply", {".toml"})}
    for name, (operator, extensions) in handlers.items():
        cls = getattr(bpy.types, name)
        assert cls.bl_import_operator == operator
        assert set(cls.bl_file_extensions.split(";")) == extensions
        module, _, op = operator.partition(".")
        assert "filepath" in getattr(getattr(bpy.ops, module), op).get_rna_type().properties.keys()
        assert cls.poll_drop(bpy.context) is False           # no 3D viewport under the mouse here


def test_a_dropped_deck_scan_and_preset_do_the_expected_thing(scene, tmp_path):
    V, quads, tris = grid_sheet(n=10, size=60.0)
    (tmp_path / "sheet.bdf").write_text(bdf_deck(V, quads, tris))
    assert bpy.ops.pse.import_cae(filepath=str(tmp_path / "sheet.bdf")) == {"FINISHED"}
    part = bpy.context.view_layer.objects.active
    assert part.name == "sheet" and len(part.data.vertices) == len(V)
    assert bpy.ops.pse.preset_apply(filepath=str(ROOT / "presets" / "worst_case.toml")) == {"FINISHED"}
    assert part.pse.sampling == "uniform"
    part.pse.samples, part.pse.variants = 200, 3
    assert bpy.ops.pse.zones_compute() == {"FINISHED"}
    rng = np.random.default_rng(1)
    scan = V[rng.permutation(len(V))[: len(V) // 2]] + [0.0, 0.0, 0.05]
    np.savetxt(tmp_path / "scan.xyz", scan)
    assert bpy.ops.pse.import_scan(filepath=str(tmp_path / "scan.xyz")) == {"FINISHED"}
    cloud = bpy.data.objects["scan"]
    assert len(cloud.data.vertices) == len(scan) and len(cloud.data.polygons) == 0
    co = np.empty(len(scan) * 3, np.float32)
    cloud.data.vertices.foreach_get("co", co)
    mm = ext("pse_addon.units").mm_per_unit(bpy.context.scene)          # scene units -> mm
    np.testing.assert_allclose(co.reshape(-1, 3) * mm, scan, atol=1e-3)
    (tmp_path / "bad.xyz").write_text("1 2\n3 4\n")
    with pytest.raises(RuntimeError, match="must hold x y z per line"):
        bpy.ops.pse.import_scan(filepath=str(tmp_path / "bad.xyz"))
