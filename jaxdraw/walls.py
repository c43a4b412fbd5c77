"""Walls: straight segments a disk can touch on either face or at an end point.

A wall segment runs from a to b and translates with a constant velocity v:
a(t) = a0 + v t, b(t) = b0 + v t. A wall with a removal time stops acting
from that time on (the drawpoint opening); the times live in
``Params.wall_remove_at`` so that a run can change them without recompiling.
The point of a segment closest to a disk centre x is

    s = clip(((x - a).(b - a)) / |b - a|^2, 0, 1),    c = a + s (b - a),

so a disk touches the interior (0 < s < 1) or an end point (s = 0 or 1). Where
two segments of one polyline share a vertex, the later segment ignores contacts
at its start point: a disk on the outside of a corner then touches the vertex
once, not twice.

Sides. A contact with a segment's interior remembers the face it was made on:
side = sign(m.(x - a)) with the unit normal m = (-(b - a)_y, (b - a)_x) / |b - a|,
recorded when the disk and the wall are first listed together. The gap is then
measured from that face,

    gap = side * m.(x - a)   (interior),     gap = |x - c|   (end points),

so a disk pressed into a wall by a deep overlap elsewhere is pushed back
towards its own face even after its centre has crossed the segment's line
(gap < 0, overlap R - gap > R), instead of being pushed out of the far face.
Over an end point (s clipped to 0 or 1) the side follows the disk, so a disk
may go round the end of a free-standing wall.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Walls:
    """Wall segments, arrays of leading size ``[W]``.

    start, end: [W, 2] end points at t = 0 [m]; velocity: [W, 2] [m/s];
    material: [W] material ids; skip_start: [W] True where the start point is
    shared with the previous segment of the same polyline.
    """

    start: jax.Array
    end: jax.Array
    velocity: jax.Array
    material: jax.Array
    skip_start: jax.Array

    @property
    def count(self) -> int:
        return self.start.shape[0]


def wall_positions(walls: Walls, time):
    """End points [W, 2] of every wall at ``time``."""
    shift = walls.velocity * time
    return walls.start + shift, walls.end + shift


def closest_point(x, a, b, skip_start):
    """Closest point on segments (a, b) to points x, broadcasting.

    Returns (point [..., 2], valid [...]); valid is False where the closest
    point is a start vertex owned by the previous segment.
    """
    ab = b - a
    length2 = jnp.sum(ab * ab, axis=-1)
    safe_len2 = jnp.where(length2 > 0, length2, 1)
    s = jnp.clip(jnp.sum((x - a) * ab, axis=-1) / safe_len2, 0, 1)
    point = a + s[..., None] * ab
    valid = ~(skip_start & (s <= 0))
    return point, valid


def wall_gap(x, a, b, skip_start, side):
    """Gap between disk centres x and segments (a, b), measured from the face
    ``side`` (+1, -1, or 0 for none yet: then the current one), broadcasting.

    Returns (gap [...], n [..., 2] unit vector from the centre towards the
    wall, valid [...], side [...] to store: the contact's face, which follows
    the disk over the end points).
    """
    ab = b - a
    length2 = jnp.sum(ab * ab, axis=-1)
    safe_len2 = jnp.where(length2 > 0, length2, 1)
    raw = jnp.sum((x - a) * ab, axis=-1) / safe_len2
    s = jnp.clip(raw, 0, 1)
    point = a + s[..., None] * ab
    valid = ~(skip_start & (s <= 0))
    inv_len = jax.lax.rsqrt(safe_len2)
    mx, my = -ab[..., 1] * inv_len, ab[..., 0] * inv_len
    signed = mx * (x[..., 0] - a[..., 0]) + my * (x[..., 1] - a[..., 1])
    current = jnp.where(signed < 0, -1, 1).astype(x.dtype)
    interior = (raw > 0) & (raw < 1) & (length2 > 0)
    face = jnp.where(interior & (side != 0), side, current)
    # End points: the direction to the closest point (zero where coincident).
    dx, dy = point[..., 0] - x[..., 0], point[..., 1] - x[..., 1]
    d2 = dx * dx + dy * dy
    radial = d2 > 0
    d = jnp.where(radial, jnp.sqrt(jnp.where(radial, d2, 1)), 0)
    inv = jnp.where(radial, 1 / jnp.where(radial, d, 1), 0)
    gap = jnp.where(interior, face * signed, d)
    nx = jnp.where(interior, -face * mx, dx * inv)
    ny = jnp.where(interior, -face * my, dy * inv)
    return gap, jnp.stack([nx, ny], axis=-1), valid, face
