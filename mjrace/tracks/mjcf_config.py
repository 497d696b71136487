"""Sizes, resolutions and colours of the track model (:class:`TrackMjcfConfig`), and the ids of
its geoms in a compiled model (:class:`TrackGeoms`). Built by :mod:`mjrace.tracks.mjcf`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

RGBA = tuple[float, float, float, float]


@dataclass(frozen=True)
class TrackMjcfConfig:
    """Sizes, resolutions and colours of the track model.

    Attributes:
        wall_height_m: wall height above the road surface.
        wall_thickness_m: wall thickness (the boxes extend outward from the boundary).
        wall_depth_m: how far the walls reach below the road surface (no gap at the bottom).
        wall_segment_length_m: longest wall box on a track of ``reference_width_m`` (straights).
        wall_sagitta_tol_m: largest allowed distance between a box chord and the boundary, on a
            track of ``reference_width_m`` (sets the box length in curves).
        wall_overlap_m: each box extends this far past both ends of its chord.
        reference_width_m: road width at which the two lengths above apply; wider tracks scale
            them by ``mean width / reference_width_m``.
        max_wall_segments_per_side: cap on boxes per side; if exceeded the lengths are scaled up.
        wall_sample_step_m: spacing of the dense boundary samples the chords are chosen from.
        wall_ray_mesh_length_m: each side's ray/visual wall mesh is split into pieces about this
            long (0: one mesh per side). ``mj_multiRay`` culls a geom by its bounding sphere
            against the lidar range, so short pieces spare every ray the triangles of the far
            parts of the track; one mesh per side made every ray test every wall triangle.
        road_plane_margin_m: the road plane extends this far beyond the track's bounding box.
        slab_length_m: length of a road slab along the centerline (elevation/banking only).
        slab_thickness_m: thickness of a road slab.
        slab_margin_m: slabs reach this far beyond the boundaries (under the walls).
        slab_max_kink_rad: a slab whose four top corners are not coplanar (twist) is split
            across the road into strips until the kink of each strip's surface along the road
            (twist over length) is at most this.
        slab_max_strips: the most strips per slab.
        deck_thickness_m: thickness of a bridge deck below its road (visual).
        pillar_spacing_m: spacing of the pillars along a bridge, each side of its road.
        pillar_width_m: side of a pillar's square section.
        pillar_clearance_m: a pillar stands at least this far outside the road below it.
        road_pieces: build the slabs at all (elevation/banking only). A
            :class:`~mjrace.sim.world.World` whose cars stand on tangent planes
            (:mod:`mjrace.sim.road_contact`) leaves them out: nothing in it would touch them
            and they cost the collision broadphase (1,400 geoms on a 290 m generated track).
        kerb_width_m: width of the kerb stripes inside each boundary (visual only).
        kerb_stripe_length_m: length of one red or white kerb stripe.
        visual_step_m: spacing along s of the road and kerb mesh vertices.
        max_visual_samples: cap on that sampling for long tracks.
        visual_lift_m: height of the road ribbon above the road surface (avoids z-fighting).
        line_width_m: width of the checkpoint markers.
        start_line_length_m: length along the road of the chequered start/finish band at
            ``s = 0`` (a white box with black squares on it; visual only, group ``GROUP_ROAD``,
            which lidar rays ignore).
        start_square_m: side of one square of the band, about (rounded so that whole squares
            fill the road width).
        checkpoint_spacing_m: spacing of the checkpoint markers along s (0: none).
        max_checkpoint_markers: cap on the number of checkpoint markers.
        road_rgba: asphalt colour.
        kerb_red_rgba: colour of the red kerb stripes.
        kerb_white_rgba: colour of the white kerb stripes.
        wall_rgba: wall colour.
        ground_rgba: colour of the ground plane.
        line_rgba: colour of the start/finish band (its white squares).
        start_square_rgba: colour of the band's dark squares.
        checkpoint_rgba: checkpoint marker colour.
        sky_top_rgb: colour of the sky straight up (the skybox texture ``"mjrace_sky"``, a
            gradient; without one the renderers show black above the horizon).
        sky_horizon_rgb: colour of the sky at and below the horizon.
        haze_rgba: colour the ground and sky fade to at the horizon (``visual.rgba.haze``).
        camera_fovy_deg: field of view of the overhead camera.
        camera_margin: the overhead camera frames the track's bounding box times this.
        light_height_m: height of the lights above the track (scaled by the track size).
        cast_shadows: shadows (the main cost of software rendering).
        timestep_s: physics step of a model made by :func:`build_track_spec`.
        offscreen_size: (width, height) of the offscreen buffer of such a model.
    """

    wall_height_m: float = 0.5
    wall_thickness_m: float = 0.3
    wall_depth_m: float = 0.2
    wall_segment_length_m: float = 2.0
    wall_sagitta_tol_m: float = 0.02
    wall_overlap_m: float = 0.05
    reference_width_m: float = 7.0
    max_wall_segments_per_side: int = 800
    wall_ray_mesh_length_m: float = 20.0
    wall_sample_step_m: float = 0.1
    road_plane_margin_m: float = 20.0
    slab_length_m: float = 2.0
    slab_thickness_m: float = 0.3
    slab_margin_m: float = 0.5
    slab_max_kink_rad: float = 0.001
    slab_max_strips: int = 16
    deck_thickness_m: float = 0.6
    pillar_spacing_m: float = 12.0
    pillar_width_m: float = 0.8
    pillar_clearance_m: float = 1.0
    road_pieces: bool = True
    kerb_width_m: float = 0.4
    kerb_stripe_length_m: float = 1.0
    visual_step_m: float = 0.5
    max_visual_samples: int = 6000
    visual_lift_m: float = 0.003
    line_width_m: float = 0.3
    start_line_length_m: float = 1.0
    start_square_m: float = 0.5
    checkpoint_spacing_m: float = 10.0
    max_checkpoint_markers: int = 200
    road_rgba: RGBA = (0.25, 0.25, 0.27, 1.0)
    kerb_red_rgba: RGBA = (0.8, 0.1, 0.1, 1.0)
    kerb_white_rgba: RGBA = (0.95, 0.95, 0.95, 1.0)
    wall_rgba: RGBA = (0.6, 0.62, 0.7, 1.0)
    ground_rgba: RGBA = (0.3, 0.5, 0.25, 1.0)
    line_rgba: RGBA = (1.0, 1.0, 1.0, 1.0)
    start_square_rgba: RGBA = (0.05, 0.05, 0.05, 1.0)
    checkpoint_rgba: RGBA = (0.2, 0.6, 1.0, 0.35)
    sky_top_rgb: tuple[float, float, float] = (0.33, 0.55, 0.85)
    sky_horizon_rgb: tuple[float, float, float] = (0.85, 0.9, 0.95)
    haze_rgba: RGBA = (0.85, 0.9, 0.95, 1.0)
    camera_fovy_deg: float = 45.0
    camera_margin: float = 1.1
    light_height_m: float = 50.0
    cast_shadows: bool = False
    timestep_s: float = 0.005
    offscreen_size: tuple[int, int] = (1280, 720)


@dataclass
class TrackGeoms:
    """Names of what :func:`add_track_to_spec` added, to resolve ids after compile.

    Attributes:
        road: collision road geoms (``["road"]`` or slabs ``road_{i}``).
        wall_left: left wall collision boxes, in order of s.
        wall_right: right wall collision boxes, in order of s.
        wall_left_visual: the left wall's ray/visual mesh geoms, in order of s.
        wall_right_visual: the right wall's ray/visual mesh geoms, in order of s.
        road_visual: road, kerb and ground visual geoms.
        bridges: the decks and pillars of the bridges at crossings (visual).
        start_line: the start/finish band (white box) at ``s = 0``.
        start_squares: the band's dark squares.
        checkpoints: checkpoint marker geoms.
        camera: the overhead camera.
        lights: light names.
        wall_left_s: ``(n, 2)`` start and end arc length of each left wall box.
        wall_right_s: ``(n, 2)`` start and end arc length of each right wall box.
    """

    road: list[str] = field(default_factory=list)
    wall_left: list[str] = field(default_factory=list)
    wall_right: list[str] = field(default_factory=list)
    wall_left_visual: list[str] = field(default_factory=list)
    wall_right_visual: list[str] = field(default_factory=list)
    road_visual: list[str] = field(default_factory=list)
    bridges: list[str] = field(default_factory=list)
    start_line: str = "start_line"
    start_squares: list[str] = field(default_factory=list)
    checkpoints: list[str] = field(default_factory=list)
    camera: str = "overhead"
    lights: list[str] = field(default_factory=list)
    wall_left_s: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    wall_right_s: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    @property
    def n_walls(self) -> int:
        return len(self.wall_left) + len(self.wall_right)

    def ids(self, model: mujoco.MjModel, names: list[str]) -> np.ndarray:
        """Geom ids of ``names`` in a compiled ``model``."""
        return np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in names],
                        dtype=int)

    def wall_ids(self, model: mujoco.MjModel) -> np.ndarray:
        """Ids of all wall collision boxes (left then right)."""
        return self.ids(model, self.wall_left + self.wall_right)
