"""Decks the tests write: the built-in plate as an Abaqus deck with node IDs of its own."""

from core.geometry.parts import hinge_plate


def plate_deck(path, spacing: float = 3.0, first_node: int = 1):
    """The built-in plate at ``spacing`` mm as an Abaqus deck of S3 shells (1.2 mm steel), its nodes
    numbered from ``first_node``; returns the part."""
    part = hinge_plate(spacing=spacing)
    lines = ["*NODE"] + [f"{first_node + i}, {x:.6f}, {y:.6f}, {z:.6f}" for i, (x, y, z) in enumerate(part.vertices)]
    lines += ["*ELEMENT, TYPE=S3, ELSET=PLATE"] + [f"{e + 1}, {a + first_node}, {b + first_node}, {c + first_node}"
                                                  for e, (a, b, c) in enumerate(part.faces)]
    lines += ["*SHELL SECTION, ELSET=PLATE, MATERIAL=STEEL", "1.2", "*MATERIAL, NAME=STEEL", "*ELASTIC",
              "210000.0, 0.3"]
    path.write_text("\n".join(lines) + "\n")
    return part
