"""Helpers shared by the test modules (importable because pytest puts ``tests/`` on the path)."""

from __future__ import annotations


def wall_contact(world) -> bool:
    """Whether any car's chassis touches a wall in ``world``'s current contacts."""
    walls, chassis = set(world.wall_geom_ids.tolist()), set(world.chassis_geom_ids.tolist())
    d = world.data
    for c in d.contact[: d.ncon]:
        g1, g2 = int(c.geom[0]), int(c.geom[1])
        if (g1 in walls and g2 in chassis) or (g2 in walls and g1 in chassis):
            return True
    return False
