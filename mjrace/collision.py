"""Collision bitmasks and geom groups shared by the track and car models.

MuJoCo makes two geoms collide when ``(contype1 & conaffinity2) or (contype2 & conaffinity1)``.
The layout below keeps the number of collision pairs small (the step's main cost with hundreds
of wall pieces): walls only ever collide with car chassis, the road only with the cars' frictionless
support spheres, and chassis with walls and with each other.

==================  =========  ============  ===========================================
geom                contype    conaffinity   why
==================  =========  ============  ===========================================
road (plane/slabs)  0          SUPPORT       holds the cars up, nothing else
car support sphere  SUPPORT    0             frictionless vertical contact (condim 1)
wall piece (box)    WALL       0             stops chassis only
car chassis box     CHASSIS    WALL|CHASSIS  hits walls and the other car
visual geoms        0          0             never collide (rays may still hit them)
==================  =========  ============  ===========================================

Geom groups select what a lidar ray can hit (``mj_multiRay``'s ``geomgroup`` mask) and what the
renderer shows (groups 0-2 are visible by default).
"""

from __future__ import annotations

import numpy as np

SUPPORT_BIT = 1
WALL_BIT = 2
CHASSIS_BIT = 4

GROUND_CONTYPE, GROUND_CONAFFINITY = 0, SUPPORT_BIT
SUPPORT_CONTYPE, SUPPORT_CONAFFINITY = SUPPORT_BIT, 0
WALL_CONTYPE, WALL_CONAFFINITY = WALL_BIT, 0
CHASSIS_CONTYPE, CHASSIS_CONAFFINITY = CHASSIS_BIT, WALL_BIT | CHASSIS_BIT

#: Road surface, kerbs, start line and checkpoint markers (visible; rays ignore them).
GROUP_ROAD = 0
#: Car visual meshes and wheels (visible; rays ignore them).
GROUP_CAR_VISUAL = 1
#: Visual wall mesh (visible; lidar rays hit it: one cheap mesh instead of many boxes).
GROUP_WALL_RAY = 2
#: Car chassis collision box (hidden; lidar rays hit it to see the opponent).
GROUP_CAR_RAY = 3
#: Wall collision pieces (hidden; rays ignore them).
GROUP_WALL_COLLISION = 4
#: Car support spheres and other hidden helpers.
GROUP_HIDDEN = 5


def ray_geomgroup() -> np.ndarray:
    """The ``geomgroup`` mask for ``mj_multiRay``: walls (visual mesh) and car chassis only."""
    mask = np.zeros(6, dtype=np.uint8)
    mask[GROUP_WALL_RAY] = 1
    mask[GROUP_CAR_RAY] = 1
    return mask
