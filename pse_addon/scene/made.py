"""What the extension made inside a datablock: shape keys, attributes and vertex groups.

Shape keys, attributes and vertex groups are not ID datablocks, so they cannot carry the tag
(``names.MARK``) that every object, action and node group the extension makes carries. Their
names are recorded instead, by role, in an ID property of the datablock that holds them (the
shape keys' ``Key``, the mesh, the object). Only what is recorded is ever replaced or removed:
a name is not a tag, and the user's own ``PSE_...`` keys, attributes and groups are theirs.

Blender gives a new item another name when the asked one is taken (``PSE_0001.001``); the name
it really got is the one recorded, and callers use that name from then on.
"""

from __future__ import annotations

#: ID property prefix of the records: ``pse_made_<role>`` holds a list of names.
RECORD = "pse_made_{}"


def names_of(owner, role: str) -> list[str]:
    """The names recorded under ``role`` on ``owner`` (an ID datablock), oldest first."""
    if owner is None:
        return []
    return [str(n) for n in owner.get(RECORD.format(role), [])]


def remember(owner, role: str, name: str) -> None:
    """Record ``name`` as made by the extension under ``role``."""
    taken = names_of(owner, role)
    if name not in taken:
        owner[RECORD.format(role)] = taken + [name]


def forget(owner, role: str, name: str | None = None) -> None:
    """Drop ``name`` (or the whole role) from the record."""
    key = RECORD.format(role)
    if owner is None or key not in owner:
        return
    kept = [] if name is None else [n for n in names_of(owner, role) if n != name]
    if kept:
        owner[key] = kept
    else:
        del owner[key]


def add_shape_key(part, role: str, name: str):
    """A new shape key on ``part``'s mesh, relative to the Basis and recorded under ``role``
    on the mesh's shape-key datablock."""
    kb = part.shape_key_add(name=name, from_mix=False)
    key = part.data.shape_keys
    kb.relative_key = key.reference_key
    remember(key, role, kb.name)
    return kb


def shape_keys(part, role: str) -> list:
    """The key blocks of ``part`` recorded under ``role`` that still exist (in record order)."""
    key = part.data.shape_keys
    if key is None:
        return []
    blocks = key.key_blocks
    return [blocks[n] for n in names_of(key, role) if n in blocks]


def remove_shape_keys(part, role: str) -> None:
    """Remove the shape keys recorded under ``role`` (and nothing else), then the record."""
    for kb in shape_keys(part, role):
        part.shape_key_remove(kb)
    key = part.data.shape_keys
    if key is not None:
        forget(key, role)
