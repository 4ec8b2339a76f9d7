"""Add-on tests: real Blender through the bpy module, the extension installed
from this repository into an isolated user folder, a fresh scene per test."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "support"))
import blender_env  # noqa: E402  (sets BLENDER_USER_RESOURCES, imports bpy)

blender_env.install_from_repo()

from addon_helpers import ext, make_part  # noqa: E402


@pytest.fixture
def scene():
    return blender_env.fresh_scene()


@pytest.fixture(scope="session")
def demo_geometry():
    return ext("core").hinge_plate(spacing=3.0)




@pytest.fixture
def part(scene, demo_geometry):
    return make_part(scene, demo_geometry)
