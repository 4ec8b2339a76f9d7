"""Edit Control Net: moving a point of the edit lattice deforms the part by the
exact PSE map of its basis, gives the engine's rho, turns the sphere of a point outside its zone red;
Keep stores the edit as a shape key, Discard leaves the part exactly as before."""

import bpy
import numpy as np
import pytest
from addon_helpers import evaluated, ext, key_coordinates, snapshot

core = ext("core")
edit_net = ext("pse_addon.edit.session")
store = ext("pse_addon.scene.store")
names = ext("pse_addon.names")
zones_mod = ext("pse_addon.scene.zones")


def _move(part, moves_mm):
    """Move edit-lattice points as a script would: co_deform, then a depsgraph update.

    ``moves_mm``: {engine index J: (3,) move in the part's space, mm}."""
    session = edit_net.session_of(part)
    lat = bpy.data.objects[session.lattice]
    co = np.empty(len(lat.data.points) * 3, dtype=np.float32)
    lat.data.points.foreach_get("co_deform", co)
    co = co.reshape(-1, 3)
    for J, move in moves_mm.items():
        b = int(np.flatnonzero(session.order == J)[0])          # Blender's index of point J
        local = (session.axes @ np.asarray(move, dtype=float)) / session.size
        co[b] = session.rest[b] + local
        lat.data.points[b].co_deform = co[b].tolist()
    bpy.context.view_layer.update()


def _engine_rho(res, V, F, dP, limit=1.0):
    W = res["envelope"].weights(V, outside="clamp")
    N = core.vertex_normals(V, F)
    d = np.einsum("vi,vi->v", N, W @ dP)
    return float(np.max(np.abs(d)) / limit)


@pytest.mark.parametrize("with_variants", [False, True])
def test_moving_lattice_points_is_the_exact_pse_map(part, demo_geometry, with_variants):
    op = bpy.ops.pse.variants_generate if with_variants else bpy.ops.pse.zones_compute
    assert op() == {"FINISHED"}
    before = snapshot()
    assert bpy.ops.pse.edit_begin() == {"FINISHED"}
    assert part.pse.editing and bpy.context.active_object.name == names.edit_lattice_name(part.name)
    assert bpy.data.objects[names.lattice_name(part.name)].hide_viewport      # the envelope steps aside
    res = store.load_results(part)
    g = len(res["radii"])
    free = np.flatnonzero(~res["frozen"])
    J1, J2 = int(free[0]), int(free[len(free) // 2])
    dP = np.zeros((g, 3))
    dP[J1] = [0.0, 0.0, 0.4 * res["radii"][J1]]
    dP[J2] = [0.3 * res["radii"][J2], -0.2 * res["radii"][J2], 0.0]
    _move(part, {J1: dP[J1], J2: dP[J2]})
    V = demo_geometry.vertices
    expected = res["envelope"].deform(V, dP)                    # the engine's PSE map
    np.testing.assert_allclose(key_coordinates(part, names.EDIT_KEY), expected, atol=2e-4)
    co, _ = evaluated(part)                                     # shown as nominal + F (edit - nominal)
    F = ext("pse_addon.scene.heatmap").exaggeration(part) if with_variants else 1.0
    np.testing.assert_allclose(co, V + F * (expected - V), atol=2e-3 * max(F, 1.0))
    assert part.pse.edit_rho == pytest.approx(_engine_rho(res, V, demo_geometry.faces, dP), rel=1e-5)
    assert part.pse.edit_inside
    assert part.data.color_attributes.active_color_name == names.EDIT_COLOR
    # A point beyond its radius: not inside, its sphere red, the others not.
    dP[J1] = [0.0, 0.0, 1.5 * res["radii"][J1]]
    _move(part, {J1: dP[J1]})
    assert not part.pse.edit_inside
    zones = zones_mod.find_zones(part)
    col = np.empty(len(zones.data.vertices) * 4, dtype=np.float32)
    zones.data.color_attributes[names.ZONE_COLOR].data.foreach_get("color", col)
    Jv = np.empty(len(zones.data.vertices), dtype=np.int32)
    zones.data.attributes[names.ZONE_POINT].data.foreach_get("value", Jv)
    red = np.all(np.isclose(col.reshape(-1, 4), zones_mod.OUTSIDE, atol=1e-6), axis=1)
    assert set(Jv[red]) == {J1}
    rho = _engine_rho(res, V, demo_geometry.faces, dP)
    assert part.pse.edit_rho == pytest.approx(rho, rel=1e-5)
    # Keep: a shape key with the edit, its rho recorded; the edit lattice gone, the envelope back.
    assert bpy.ops.pse.edit_end(keep=True) == {"FINISHED"}
    assert not part.pse.editing and edit_net.session_of(part) is None
    np.testing.assert_allclose(key_coordinates(part, "PSE_edit_001"), res["envelope"].deform(V, dP), atol=2e-4)
    kept = edit_net.kept_edits(part)["PSE_edit_001"]
    assert kept["rho"] == pytest.approx(rho, rel=1e-5) and kept["inside"] is False
    np.testing.assert_allclose(kept["displacements_mm"], dP, atol=1e-5)      # float32 lattice points
    assert names.edit_lattice_name(part.name) not in bpy.data.objects
    assert not bpy.data.objects[names.lattice_name(part.name)].hide_viewport
    zones.data.color_attributes[names.ZONE_COLOR].data.foreach_get("color", col)
    assert not np.all(np.isclose(col.reshape(-1, 4), zones_mod.OUTSIDE, atol=1e-6), axis=1).any()
    after = snapshot()
    assert after[part.name]["keys"] == before[part.name]["keys"] + ["PSE_edit_001"] or \
        (not before[part.name]["keys"] and after[part.name]["keys"] == ["Basis", "PSE_edit_001"])


@pytest.mark.parametrize("with_variants", [False, True])
def test_discard_leaves_the_part_exactly_as_before(part, with_variants):
    op = bpy.ops.pse.variants_generate if with_variants else bpy.ops.pse.zones_compute
    assert op() == {"FINISHED"}
    bpy.context.scene.frame_set(2)
    before = snapshot()
    me = part.data
    state = (me.color_attributes.active_color_name, part.show_only_shape_key, part.active_shape_key_index)
    keys_before = {k.name: key_coordinates(part, k.name) for k in me.shape_keys.key_blocks} if me.shape_keys else {}
    assert bpy.ops.pse.edit_begin() == {"FINISHED"}
    res = store.load_results(part)
    J = int(np.flatnonzero(~res["frozen"])[0])
    _move(part, {J: [0.0, 0.0, 0.5 * res["radii"][J]]})
    assert part.pse.edit_rho > 0
    assert bpy.ops.pse.edit_end(keep=False) == {"FINISHED"}
    assert snapshot() == before
    assert (me.color_attributes.active_color_name, part.show_only_shape_key, part.active_shape_key_index) == state
    for name, co in keys_before.items():
        np.testing.assert_array_equal(key_coordinates(part, name), co)
    assert bpy.context.active_object == part


def test_edit_needs_zones_and_one_session(part):
    assert not bpy.ops.pse.edit_begin.poll()
    with pytest.raises(ValueError, match="no zones yet"):
        edit_net.begin(bpy.context, part)
    assert bpy.ops.pse.zones_compute() == {"FINISHED"}
    assert bpy.ops.pse.edit_begin() == {"FINISHED"}
    with pytest.raises(ValueError, match="already being edited"):
        edit_net.begin(bpy.context, part)
    assert not bpy.ops.pse.edit_begin.poll()
    assert bpy.ops.pse.edit_end(keep=False) == {"FINISHED"}
    assert not bpy.ops.pse.edit_end.poll()


def test_grabbing_a_point_in_edit_mode_moves_the_part(part, demo_geometry):
    assert bpy.ops.pse.zones_compute() == {"FINISHED"}
    assert bpy.ops.pse.edit_begin() == {"FINISHED"}
    session = edit_net.session_of(part)
    lat = bpy.data.objects[session.lattice]
    lat_name = lat.name
    bpy.ops.object.mode_set(mode="EDIT")
    b = 5
    for i, p in enumerate(lat.data.points):
        p.select = i == b
    bpy.ops.transform.translate(value=(0.0, 0.0, 0.5))        # G Z 0.5 (mm: the part is in mm)
    bpy.context.view_layer.update()
    J = int(session.order[b])
    dP = np.zeros((len(session.radii), 3))
    dP[J] = [0.0, 0.0, 0.5]
    res = store.load_results(part)
    np.testing.assert_allclose(key_coordinates(part, names.EDIT_KEY), res["envelope"].deform(demo_geometry.vertices, dP),
                               atol=2e-4)
    assert bpy.ops.pse.edit_end(keep=True) == {"FINISHED"}     # leaves Edit Mode, keeps the edit
    assert lat_name not in bpy.data.objects and "PSE_edit_001" in part.data.shape_keys.key_blocks


@pytest.mark.parametrize("basis, mode", [("bezier", "nominal"), ("bezier", "best_fit"), ("bspline", "nominal"),
                                         ("bspline", "best_fit")])
def test_a_live_edit_step_by_step_equals_the_whole_computation(demo_geometry, basis, mode):
    """A live edit adds the moved points' columns of W to the last shape; after a run of moves of
    one, a few and many points, and back to rest, its shape, deviations, rho and colours equal
    those computed from scratch: W dP, the reference's deviations, the heat map's ratio and
    colour map (dense Bezier and sparse B-spline W; the nominal and a best-fit reference)."""
    live = ext("pse_addon.edit.live")
    heatmap = ext("pse_addon.scene.heatmap")
    colormaps = ext("pse_addon.scene.colormaps")
    V = demo_geometry.vertices
    N = core.vertex_normals(V, demo_geometry.faces)
    kw = {} if basis == "bezier" else dict(degree=2)
    env = core.Envelope.around(V, (5, 4, 3), basis=basis, padding=0.02, **kw)
    W = env.weights(V, outside="clamp")
    required = np.ones(len(V), bool)
    required[::7] = False
    lower, upper = np.full(len(V), -0.5), np.full(len(V), 0.8)
    ref = core.reference.datums.nominal() if mode == "nominal" else core.reference.datums.best_fit(W, N, V, required)
    mm = 1000.0
    basis_co = (V / mm).astype(np.float32)
    shape = live.LiveShape(live.column_weights(env, V), N, V, ref, lower, upper, required, basis_co, mm)
    rng = np.random.default_rng(7)
    dP = np.zeros((env.g, 3))
    steps = [[3], [3], [10, 20], list(range(env.g)), [0], [5, 6, 7]]
    for k, moved in enumerate(steps):
        dP[moved] += rng.normal(scale=0.3, size=(len(moved), 3))
        rho = shape.move(dP)
        whole = W @ dP
        np.testing.assert_allclose(shape.shift, whole, rtol=0, atol=1e-12)
        np.testing.assert_allclose(shape.coordinates, basis_co + whole / mm, rtol=0, atol=1e-6)
        d = ref.deviations(W, N, V, dP[None])[:, 0]
        np.testing.assert_allclose(shape.deviation, d, rtol=0, atol=1e-12)
        ratio = heatmap.deviation_ratio(d, lower, upper, required)
        np.testing.assert_allclose(shape.ratio, ratio, rtol=1e-12, atol=1e-15)
        assert rho == pytest.approx(np.abs(ratio[required]).max(), rel=1e-12)
        np.testing.assert_allclose(shape.colors(), colormaps.deviation_colors(ratio), rtol=0, atol=1e-6)
    assert shape.full_products == 2          # the first move and the one of every point; the rest by columns
    dP[:] = 0.0
    assert shape.move(dP) == 0.0 and not shape.shift.any()           # back at rest: exactly nominal
    np.testing.assert_array_equal(shape.coordinates, basis_co)
