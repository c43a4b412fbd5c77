"""Walls: straight segments a disk can touch on either face or at an end point.

A wall segment runs from a to b and translates with a constant velocity v:
a(t) = a0 + v t, b(t) = b0 + v t. A wall may also rotate at a constant
angular velocity w [rad/s, counter-clockwise positive] about a centre c that
translates with it, and a servo may move it along a direction d by an offset
s(t) that it controls (:mod:`jaxdraw.engine.servo`):

    c(t) = c0 + v t + s(t) d,     a(t) = c(t) + R(w t) (a0 - c0),

R(theta) the rotation by theta; a point p of the wall moves with the surface
velocity v + s'(t) d + w x (p - c(t)), which is the wall's velocity in the
contact law at the contact point (:func:`surface_velocity`). A scene without
rotating or servo walls traces neither: its walls are a0 + v t as before.
A wall with a removal time stops acting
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
Over a free end point (s clipped to 0 or 1) the side follows the disk, so a
disk may go round the end of a free-standing wall. At a vertex shared by two
segments of a polyline the face passes from the segment whose interior the
disk is over to the other one, and a disk past the line at such a vertex is
held by the face of the segment that owns the vertex (measured from that
segment's line extended), so a disk pressed into a floor of several segments
stays held as it slides from one to the next.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from jaxdraw.engine.state import ContactList, ServoState


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Rotation:
    """Rotating segments, arrays [W]: centre c0 at t = 0 [m] ([W, 2]) and
    angular velocity w [rad/s] (0 for segments that do not rotate)."""

    center: jax.Array
    angular_velocity: jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Servo:
    """Servo-controlled polylines (groups), see :mod:`jaxdraw.engine.servo`.

    group: [W] int32, the group each segment moves with (S: none);
    direction: [S, 2] unit vectors d the groups move along; force: [S]
    target force F [N]; gain: [S] G [m/(s N)]; max_speed: [S] [m/s].
    """

    group: jax.Array
    direction: jax.Array
    force: jax.Array
    gain: jax.Array
    max_speed: jax.Array

    @property
    def count(self) -> int:
        return self.direction.shape[0]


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
    # [W] int32: the segment of the same polyline that ends where this one
    # starts, and the one that starts where this one ends (W: none).
    previous: Optional[jax.Array] = None
    following: Optional[jax.Array] = None
    # None where no segment rotates / is servo-controlled (nothing traced).
    rotation: Optional[Rotation] = None
    servo: Optional[Servo] = None

    @property
    def count(self) -> int:
        return self.start.shape[0]


def _servo_shift(servo: Servo, values):
    """[W, 2]: each segment's servo value (offset or speed, [S]) times its
    group's direction; exactly zero for segments without a servo."""
    padded = jnp.concatenate([values, jnp.zeros((1,), values.dtype)])
    direction = jnp.concatenate([servo.direction, jnp.zeros((1, 2), servo.direction.dtype)])
    g = servo.group
    return padded[g][:, None] * direction[g]


def wall_centers(walls: Walls, time, servo: Optional[ServoState] = None):
    """Rotation centres c(t) [W, 2] (:class:`Rotation` required)."""
    c = walls.rotation.center + walls.velocity * time
    if walls.servo is not None:
        c = c + _servo_shift(walls.servo, servo.offset)
    return c


def wall_positions(walls: Walls, time, servo: Optional[ServoState] = None):
    """End points [W, 2] of every wall at ``time``; ``servo``: the servo
    state (:class:`~jaxdraw.engine.state.ServoState`), needed where the
    walls have a servo."""
    shift = walls.velocity * time
    if walls.servo is not None:
        shift = shift + _servo_shift(walls.servo, servo.offset)
    a, b = walls.start + shift, walls.end + shift
    if walls.rotation is not None:
        with jax.named_scope("wall_rotation"):
            a, b = _rotated(walls, time, shift, a, b)
    return a, b


def _rotated(walls: Walls, time, shift, a, b):
    """a, b [W, 2] as c0 + shift + R(w t) (p0 - c0); segments with w = 0 are
    left exactly as they are."""
    w = walls.rotation.angular_velocity
    c0 = walls.rotation.center
    theta = w * time
    cos, sin = jnp.cos(theta)[:, None], jnp.sin(theta)[:, None]
    rotating = (w != 0)[:, None]

    def turn(p, p0):
        arm = p0 - c0
        rx, ry = arm[:, :1], arm[:, 1:]
        turned = c0 + shift + jnp.concatenate([cos * rx - sin * ry, sin * rx + cos * ry], axis=1)
        return jnp.where(rotating, turned, p)

    return turn(a, walls.start), turn(b, walls.end)


def surface_velocity(walls: Walls, k, point, time, servo: Optional[ServoState] = None):
    """Velocity [P, 2] [m/s] of the wall surface of segments k [P] at points
    [P, 2]: v + s' d + w x (p - c(t)) (module docstring). Without rotation
    or servo, the segments' velocity v itself (the points are unused)."""
    v = walls.velocity[k]
    if walls.servo is not None:
        with jax.named_scope("servo"):
            v = v + _servo_shift(walls.servo, servo.speed)[k]
    if walls.rotation is not None:
        with jax.named_scope("wall_rotation"):
            r = point - wall_centers(walls, time, servo)[k]
            w = walls.rotation.angular_velocity[k][:, None]
            v = v + w * jnp.concatenate([-r[:, 1:], r[:, :1]], axis=1)
    return v


class _Projection(NamedTuple):
    ab: jax.Array  # [..., 2] b - a
    length2: jax.Array  # [...] |b - a|^2
    safe_len2: jax.Array  # [...] |b - a|^2, 1 where the segment is a point
    raw: jax.Array  # [...] (x - a).(b - a) / |b - a|^2, unclipped
    point: jax.Array  # [..., 2] the closest point c = a + s (b - a)
    valid: jax.Array  # [...] False at a start vertex owned by the previous segment


def _project(x, a, b, skip_start) -> _Projection:
    """The module docstring's s and c, with the pieces :func:`wall_gap` reuses."""
    ab = b - a
    length2 = jnp.sum(ab * ab, axis=-1)
    safe_len2 = jnp.where(length2 > 0, length2, 1)
    raw = jnp.sum((x - a) * ab, axis=-1) / safe_len2
    s = jnp.clip(raw, 0, 1)
    point = a + s[..., None] * ab
    valid = ~(skip_start & (s <= 0))
    return _Projection(ab, length2, safe_len2, raw, point, valid)


def closest_point(x, a, b, skip_start):
    """Closest point on segments (a, b) to points x, broadcasting.

    Returns (point [..., 2], valid [...]); valid is False where the closest
    point is a start vertex owned by the previous segment.
    """
    p = _project(x, a, b, skip_start)
    return p.point, p.valid


class WallGap(NamedTuple):
    """What :func:`wall_gap` returns, broadcast over disks and segments."""

    gap: jax.Array  # [...] distance from the face (or end point) [m]
    normal: jax.Array  # [..., 2] unit vector from the centre towards the wall
    valid: jax.Array  # [...] bool, as closest_point's
    face: jax.Array  # [...] the face used, or the current one where no face applies
    region: jax.Array  # [...] int: 0 interior, -1 start vertex, +1 end vertex


def wall_gap(x, a, b, skip_start, side, shared_end=None) -> WallGap:
    """Gap between disk centres x and segments (a, b), measured from the face
    ``side`` (+1, -1, or 0 for none yet: then the current one), broadcasting.
    shared_end: where the segment's end vertex is shared with the next segment
    of its polyline (None: nowhere).

    Returns a :class:`WallGap`: (gap [...], n [..., 2] unit vector from the
    centre towards the wall, valid [...], face [...]: the face used, or the
    current one where the face does not apply (free end points), region [...]
    int: 0 interior, -1 start vertex, +1 end vertex).
    """
    ab, length2, safe_len2, raw, point, valid = _project(x, a, b, skip_start)
    inv_len = jax.lax.rsqrt(safe_len2)
    mx, my = -ab[..., 1] * inv_len, ab[..., 0] * inv_len
    signed = mx * (x[..., 0] - a[..., 0]) + my * (x[..., 1] - a[..., 1])
    current = jnp.where(signed < 0, -1, 1).astype(x.dtype)
    interior = (raw > 0) & (raw < 1) & (length2 > 0)
    region = jnp.where(interior, 0, jnp.where(raw <= 0, -1, 1))
    held = side != 0
    # The face formula applies over the interior, and past the line at a
    # shared end vertex (the line extended), where a disk's centre is on the
    # far side of the face it holds.
    by_face = interior & held
    if shared_end is not None:
        by_face = by_face | ((region == 1) & shared_end & held & (side * signed < 0) & (length2 > 0))
    face = jnp.where(by_face, side, current)
    # End points: the direction to the closest point (zero where coincident).
    dx, dy = point[..., 0] - x[..., 0], point[..., 1] - x[..., 1]
    d2 = dx * dx + dy * dy
    radial = d2 > 0
    d = jnp.where(radial, jnp.sqrt(jnp.where(radial, d2, 1)), 0)
    inv = jnp.where(radial, 1 / jnp.where(radial, d, 1), 0)
    use_face = interior | by_face
    gap = jnp.where(use_face, face * signed, d)
    nx = jnp.where(use_face, -face * mx, dx * inv)
    ny = jnp.where(use_face, -face * my, dy * inv)
    return WallGap(gap, jnp.stack([nx, ny], axis=-1), valid, face, region)


class ListedWallGaps(NamedTuple):
    """:func:`wall_gap` of the entries of a wall list, with the face each stored."""

    side: jax.Array  # [P] the face stored with each entry (0: none yet)
    gap: jax.Array  # [P] [m]
    normal: jax.Array  # [P, 2]
    valid: jax.Array  # [P]
    face: jax.Array  # [P]
    region: jax.Array  # [P]


def listed_wall_gaps(walls: Walls, c: ContactList, x, a, b, k) -> ListedWallGaps:
    """:func:`wall_gap` for the entries of a wall list ``c``: centres x [P, 2],
    wall ids k [P], ends a, b [W, 2] at the current time, each entry measured
    from its stored face."""
    side = c.side if c.side is not None else jnp.zeros_like(c.shear)
    shared_end = walls.following[k] < walls.count if walls.following is not None else None
    return ListedWallGaps(side, *wall_gap(x, a[k], b[k], walls.skip_start[k], side, shared_end))


def neighbours(start, end, skip_start):
    """(previous [W], following [W]) int32 of :class:`Walls` from the end points
    and skip_start (host side, numpy): the segment ending where a segment with
    skip_start starts, W where there is none."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    w = len(start)
    previous = np.full(w, w, np.int32)
    following = np.full(w, w, np.int32)
    for k in np.flatnonzero(np.asarray(skip_start, bool)):
        # Within a polyline the previous segment is k - 1; a closed polyline's
        # first segment follows its last, the next one ending at its start.
        if k > 0 and np.allclose(end[k - 1], start[k]):
            j = k - 1
        else:
            later = [j for j in range(k + 1, w) if np.allclose(end[j], start[k])]
            if not later:
                continue
            j = later[0]
        previous[k], following[j] = j, k
    return previous, following


def segment_distances(position, start, end, chunk: int = 4096):
    """[N, W] distance from each disk centre to each segment: the host (numpy)
    form of :func:`closest_point`, in chunks of disks to bound memory.

    Written apart from :func:`_project` on purpose: it runs in numpy on the
    scene's float64 arrays before any model exists (starting capacities, the
    deepest initial overlap), without a compile per scene shape, and it floors
    |b - a|^2 at 1e-300 and sums with einsum where the jax form uses a
    ``where`` and ``jnp.sum``; one shared formula could move the capacities
    and overlaps it reports by a rounding, and with them a run.
    """
    x = np.asarray(position, float).reshape(-1, 2)
    a, b = np.asarray(start, float).reshape(-1, 2), np.asarray(end, float).reshape(-1, 2)
    ab = b - a
    length2 = np.maximum(np.sum(ab * ab, axis=1), 1e-300)
    out = np.empty((len(x), len(a)))
    for k in range(0, len(x), chunk):
        p = x[k:k + chunk]
        s = np.clip(np.einsum("nwk,wk->nw", p[:, None] - a[None], ab) / length2, 0, 1)
        out[k:k + chunk] = np.linalg.norm(a[None] + s[..., None] * ab[None] - p[:, None], axis=-1)
    return out
