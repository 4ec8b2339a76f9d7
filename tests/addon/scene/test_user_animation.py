"""The user's animation is theirs: an action, an NLA track and a driver
on the part's shape keys survive a study, keep animating the same values at
every frame, keep their users through a save, and Clear Results puts back the
scene settings the study changed."""

import bpy
import pytest
from addon_helpers import ext, snapshot

names = ext("pse_addon.names")
FRAMES = range(0, 13)


def animate_the_users_keys(part):
    """Smile: keyframed in the active action; Blink: an action on the user's own NLA track;
    Frown: a driver."""
    part.shape_key_add(name="Basis", from_mix=False)
    smile = part.shape_key_add(name="Smile", from_mix=False)
    blink = part.shape_key_add(name="Blink", from_mix=False)
    frown = part.shape_key_add(name="Frown", from_mix=False)
    key = part.data.shape_keys
    blink.value = 0.0
    blink.keyframe_insert("value", frame=1)
    blink.value = 1.0
    blink.keyframe_insert("value", frame=9)
    blink_action = key.animation_data.action
    blink_action.name = "users_blink"
    key.animation_data.action = None
    track = key.animation_data.nla_tracks.new()
    track.name = "users track"
    ext("pse_addon.compat").nla_strip(track, "blink", 1, blink_action,
                                      blink_action.slots[0] if hasattr(blink_action, "slots") else None)
    smile.value = 0.1
    smile.keyframe_insert("value", frame=1)
    smile.value = 0.9
    smile.keyframe_insert("value", frame=12)
    key.animation_data.action.name = "users_smile"
    fcurve = frown.driver_add("value")
    fcurve.driver.expression = "frame / 100"
    return key


def values(key, frames=FRAMES):
    out = {}
    for f in frames:
        bpy.context.scene.frame_set(f)
        out[f] = {kb.name: round(kb.value, 6) for kb in key.key_blocks if not kb.name.startswith("PSE_")}
    return out


def test_users_action_track_and_driver_survive_a_study_and_clear(part, tmp_path):
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end, scene.frame_current = 10, 250, 42
    scene.display.shading.color_type = "MATERIAL"
    key = animate_the_users_keys(part)
    before = values(key)
    part.pse.variants = 6
    assert bpy.ops.pse.variants_generate() == {"FINISHED"}
    ad = key.animation_data
    assert ad.action is not None and ad.action.name == "users_smile" and ad.action.users >= 1
    assert [t.name for t in ad.nla_tracks] == ["users track", names.NLA_TRACK]
    assert ad.nla_tracks["users track"].strips[0].action.name == "users_blink"
    assert len(ad.drivers) == 1 and ad.drivers[0].driver.expression == "frame / 100"
    assert values(key) == before                                 # the user's keys read the same everywhere
    for f in range(1, 7):                                        # and frame f shows variant f
        scene.frame_set(f)
        assert [round(key.key_blocks[f"PSE_{q:04d}"].value, 6) for q in range(1, 7)] == \
            [1.0 if q == f else 0.0 for q in range(1, 7)]
    assert scene.frame_start == 1 and scene.frame_end == 6
    # a second study replaces only ours
    assert bpy.ops.pse.variants_generate() == {"FINISHED"}
    assert [t.name for t in key.animation_data.nla_tracks] == ["users track", names.NLA_TRACK]
    assert values(key) == before
    # saved and reopened: every action of the user's is still there, with its users
    path = tmp_path / "with_study.blend"
    name = part.name
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    assert {"users_smile", "users_blink"} <= {a.name for a in bpy.data.actions}
    part = bpy.data.objects[name]
    key = part.data.shape_keys
    bpy.context.view_layer.objects.active = part
    assert values(key) == before
    # Clear Results: our track and action go, the user's stay, the scene is as before the first study
    assert bpy.ops.pse.results_clear() == {"FINISHED"}
    scene = bpy.context.scene
    ad = key.animation_data
    assert ad.action.name == "users_smile" and ad.action.users >= 1
    assert [t.name for t in ad.nla_tracks] == ["users track"]
    assert not [a for a in bpy.data.actions if a.get(names.MARK)]
    assert [kb.name for kb in key.key_blocks] == ["Basis", "Smile", "Blink", "Frown"]
    assert (scene.frame_start, scene.frame_end) == (10, 250)
    assert scene.display.shading.color_type == "MATERIAL"
    assert values(key) == before
    assert scene.frame_current == 12                             # values() moved it; Clear had put back 42


def test_clear_puts_back_the_current_frame_and_the_active_colour_attribute(part):
    scene = bpy.context.scene
    part.data.color_attributes.new("paint", "BYTE_COLOR", "POINT")
    part.data.color_attributes.active_color_name = "paint"
    scene.frame_current = 77
    part.pse.variants = 3
    bpy.ops.pse.variants_generate()
    assert part.data.color_attributes.active_color_name == names.DEVIATION
    bpy.ops.pse.results_clear()
    assert scene.frame_current == 77 and part.data.color_attributes.active_color_name == "paint"
    assert "paint" in part.data.color_attributes


def test_absolute_shape_keys_are_refused_and_left_as_they_were(part):
    part.shape_key_add(name="Basis", from_mix=False)
    part.shape_key_add(name="Pose", from_mix=False)
    part.data.shape_keys.use_relative = False
    before = snapshot()
    with pytest.raises(RuntimeError, match="absolute"):
        bpy.ops.pse.variants_generate()
    assert snapshot() == before and part.data.shape_keys.use_relative is False


def test_a_users_track_named_like_ours_is_not_touched(part):
    part.shape_key_add(name="Basis", from_mix=False)
    own = part.shape_key_add(name="Own", from_mix=False)
    own.keyframe_insert("value", frame=1)
    key = part.data.shape_keys
    action = key.animation_data.action
    key.animation_data.action = None
    track = key.animation_data.nla_tracks.new()
    track.name = names.NLA_TRACK                                 # the user's, same name
    ext("pse_addon.compat").nla_strip(track, "own", 1, action,
                                      action.slots[0] if hasattr(action, "slots") else None)
    part.pse.variants = 2
    bpy.ops.pse.variants_generate()
    bpy.ops.pse.results_clear()
    tracks = key.animation_data.nla_tracks
    assert len(tracks) == 1 and tracks[0].strips[0].action == action


def test_a_users_lone_basis_key_survives_clear(part):
    part.shape_key_add(name="Basis", from_mix=False)            # the user's, with no other key
    part.pse.variants = 2
    bpy.ops.pse.variants_generate()
    bpy.ops.pse.results_clear()
    assert part.data.shape_keys is not None and [k.name for k in part.data.shape_keys.key_blocks] == ["Basis"]
    # and a Basis the study added itself goes again
    part.shape_key_clear()
    bpy.ops.pse.variants_generate()
    bpy.ops.pse.results_clear()
    assert part.data.shape_keys is None


def test_the_users_own_pse_named_keys_survive_generate_and_clear(part):
    """A name is not a tag: keys the user named PSE_..., an edit kept by Edit Control Net (Keep)
    and a key the user named like our first variant are theirs, with their coordinates."""
    import numpy as np
    from addon_helpers import key_coordinates
    part.shape_key_add(name="Basis", from_mix=False)
    mine = {}
    for i, name in enumerate(("PSE_mine", "PSE_edit_001", "PSE_0001", "PSE_fit")):
        kb = part.shape_key_add(name=name, from_mix=False)
        co = np.empty(len(kb.points) * 3, dtype=np.float32)
        kb.points.foreach_get("co", co)
        kb.points.foreach_set("co", co + np.float32(0.5 * (i + 1)))
        kb.value = 0.25 * i
        mine[name] = key_coordinates(part, name)
    key = part.data.shape_keys
    part.pse.variants = 3
    for _ in range(2):                                           # generated, then generated again
        assert bpy.ops.pse.variants_generate() == {"FINISHED"}
        ours = [kb.name for kb in key.key_blocks if kb.name not in mine and kb.name != "Basis"]
        assert ours == ["PSE_0001.001", "PSE_0002", "PSE_0003"]  # Blender's name where the user's was taken
        for name, co in mine.items():
            np.testing.assert_array_equal(key_coordinates(part, name), co)
        for f in (1, 2, 3):                                      # the timeline plays ours, never the user's
            bpy.context.scene.frame_set(f)
            assert [key.key_blocks[n].value for n in ours] == [float(q == f - 1) for q in range(3)]
            assert [key.key_blocks[n].value for n in mine] == [0.25 * i for i in range(4)]
    assert bpy.ops.pse.results_clear() == {"FINISHED"}
    assert [kb.name for kb in key.key_blocks] == ["Basis", *mine]
    for name, co in mine.items():
        np.testing.assert_array_equal(key_coordinates(part, name), co)


def test_variant_keys_of_a_file_without_records_are_replaced_not_doubled(part):
    """A file saved before keys were recorded: the keys our own tagged track plays are ours."""
    part.pse.variants = 3
    bpy.ops.pse.variants_generate()
    key = part.data.shape_keys
    for prop in [k for k in key.keys() if k.startswith("pse_made_")]:
        del key[prop]                                            # as an earlier version saved it
    part.shape_key_add(name="PSE_extra", from_mix=False)         # the user's, made since
    bpy.ops.pse.variants_generate()
    assert [kb.name for kb in key.key_blocks] == ["Basis", "PSE_extra", "PSE_0001", "PSE_0002", "PSE_0003"]
