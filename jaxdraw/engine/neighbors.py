"""Neighbour search: a cell list feeding fixed-capacity Verlet pair lists.

Disks i and j are listed as a pair when

    |x_j - x_i| < R_i + R_j + skin,

and a disk and a wall when the disk's distance to the segment is below
R_i + skin. The lists stay valid until some disk has moved more than skin / 2
since they were built (then two disks approaching each other have closed at
most one skin), or a disk and a wall together have moved more than one skin.

Lists are flat pair lists ("COO"): arrays ``i [P]`` and ``j [P]`` with each
disk pair once (i < j), in no particular order. A pair's force is computed once and
added to i and subtracted from j, so the two sides are exactly equal and
opposite. On CPUs this does a quarter of the work of a padded per-disk
neighbour table.

Cells are squares of side at least the largest cutoff 2 R_max + skin, laid
over the domain with a border of empty cells; a disk outside the domain is
counted in the nearest edge cell, which keeps the search complete. Where a
few disks are much larger than the rest (:func:`split_radius`: the paper
scene's barrier, 55 disks of 15 mm among 8,500 of 8 mm), the cells are sized
by the others, 2 R_small + skin, and each large disk searches the
(2 k + 1)^2 cells around its own (:class:`LargeDisks`), k = ceil((2 R_max +
skin) / cell); a pair with a large disk is found from the large disk's side
only. Cells a third the area hold a third the candidates. Every buffer
has a fixed capacity, so the search compiles once; when a cell or a pair list
would need more room than it has, the result carries an overflow flag instead
of dropping anything (:class:`Overflow`), and the host grows the capacity and
redoes the work (see :func:`jaxdraw.engine.lists.grow` and
:class:`jaxdraw.engine.runner.Runner`).

Empty entries hold i = N and j = N (disks) or j = W (walls).
"""

from __future__ import annotations

import dataclasses
import enum
import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxdraw.engine.pairs import close_pairs  # noqa: F401  (host side; re-exported)
from jaxdraw.engine.vec2 import norm2


class Overflow(enum.IntFlag):
    """Bits of the overflow flag: the buffers a list rebuild found too small.

    Each bit carries the message the host reports, as jax-md's
    ``PartitionErrorCode`` does; :meth:`describe` joins those of the bits set.
    """

    CELL = 1, "a grid cell held more disks than its capacity (cell_capacity)"
    PARTICLE = 2, "the disk-pair list needed more entries than its capacity (neighbor_capacity)"
    WALL = 4, "the disk-wall list needed more entries than its capacity (wall_capacity)"

    def __new__(cls, bit: int, message: str = ""):
        flag = int.__new__(cls, bit)
        flag._value_ = bit
        flag.message = message
        return flag

    def describe(self) -> str:
        """The messages of the bits set, one after another ("no overflow" for none)."""
        return "; ".join(flag.message for flag in self) or "no overflow"


# The bits by their former names.
CELL_OVERFLOW = Overflow.CELL
PARTICLE_OVERFLOW = Overflow.PARTICLE
WALL_OVERFLOW = Overflow.WALL

# Neighbour cells (dx, dy) a disk searches besides its own: the other four are
# searched from their side.
HALF_STENCIL = ((1, 0), (-1, 1), (0, 1), (1, 1))


@dataclasses.dataclass(frozen=True)
class Grid:
    """Static layout of the cell grid (hashable: it is part of the compiled step)."""

    origin: tuple[float, float]
    cell_size: float
    nx: int
    ny: int
    cell_capacity: int

    @staticmethod
    def covering(domain, cutoff: float, cell_capacity: int, max_cells: int = 2_000_000) -> "Grid":
        """A grid over domain = (xmin, ymin, xmax, ymax) with cells no smaller than cutoff."""
        xmin, ymin, xmax, ymax = domain
        size = max(cutoff, 1e-12)
        # Keep the cell count bounded for very small disks in a large domain.
        while math.ceil((xmax - xmin) / size) * math.ceil((ymax - ymin) / size) > max_cells:
            size *= 2
        nx = max(1, math.ceil((xmax - xmin) / size))
        ny = max(1, math.ceil((ymax - ymin) / size))
        return Grid((float(xmin), float(ymin)), float(size), nx, ny, int(cell_capacity))

    @property
    def padded_shape(self) -> tuple[int, int]:
        return self.nx + 2, self.ny + 2


# A scene's largest disks are searched apart (LargeDisks) where every disk
# but at most LARGE_SHARE of them is SPLIT_RATIO times smaller than the
# largest, or more.
LARGE_SHARE = 0.05
SPLIT_RATIO = 1.25


def split_radius(radius) -> "float | None":
    """The radius the cells are sized by where a few disks are much larger
    than the rest (host side): the largest radius at most 1 / SPLIT_RATIO of
    the largest disk's, where the disks above it are at most LARGE_SHARE of
    them; else None (the cells sized by the largest disk)."""
    r = np.asarray(radius, float)
    if not len(r):
        return None
    small = r[r <= r.max() / SPLIT_RATIO]
    if not len(small) or len(r) - len(small) > LARGE_SHARE * len(r) or not small.max() > 0:
        return None
    return float(small.max())


@dataclasses.dataclass(frozen=True, eq=False)
class LargeDisks:
    """The slots whose disks are larger than the cells are sized for, static.

    slots: [L] int32 slot ids, increasing; radius: the largest radius any
    other slot may hold [m] (the cells' R_small); reach: k, the cells each
    side of its own that a large disk searches.
    """

    slots: np.ndarray
    radius: float
    reach: int

    def mask(self, n: int) -> np.ndarray:
        """[n] bool: which slots are large."""
        out = np.zeros(n, bool)
        out[self.slots] = True
        return out


def radius_limits(grid: Grid, skin: float, n: int, large: "LargeDisks | None" = None) -> np.ndarray:
    """[n] the largest radius each slot may hold for the search to find every
    pair within the skin [m]: two disks of slots searched by the 3 x 3 cells
    must fit r_a + r_b + skin within a cell, so at most (cell - skin) / 2, or
    the cells' R_small (``large.radius``) where the largest disks are searched
    apart; a large slot's reach k cells each side, (k cell - skin) / 2."""
    out = np.full(n, 0.5 * (grid.cell_size - skin))
    if large is not None:
        out[:] = large.radius
        out[large.slots] = 0.5 * (large.reach * grid.cell_size - skin)
    return out


def cell_index(position, grid: Grid):
    """[N] int32 flat index of each disk's cell in the padded grid."""
    px, py = grid.padded_shape
    ix = jnp.floor((position[:, 0] - grid.origin[0]) / grid.cell_size).astype(jnp.int32)
    iy = jnp.floor((position[:, 1] - grid.origin[1]) / grid.cell_size).astype(jnp.int32)
    ix = jnp.clip(ix, 0, grid.nx - 1) + 1
    iy = jnp.clip(iy, 0, grid.ny - 1) + 1
    return ix + px * iy


MAX_PASSES = 32  # cell_members: above this many passes, a stable sort of the disks by cell


def cell_members(cell, alive, grid: Grid, return_count: bool = False):
    """Members of each cell: [cells, C] particle indices (N where empty), overflow bool.

    A cell's members are its C lowest disk ids, in increasing order (what a
    stable sort of the disks by cell gives). They are found in min(C, N)
    passes, each a scatter-min of the disks not yet taken onto their cells:
    on XLA's CPU backend 15x faster than the sort (0.048 against 0.73 ms for
    the 7,332-disk peer scene, C = 4, benchmarks/README.md), the same lists
    bit for bit. A scene whose cells hold more than :data:`MAX_PASSES`
    (one huge disk sizing the cells of small ones: a million slots) sorts
    instead, as the passes are unrolled and each costs a pass over the disks.
    """
    n = cell.shape[0]
    px, py = grid.padded_shape
    n_cells = px * py
    capacity = grid.cell_capacity
    # Dead disks go to a cell of their own past the grid, dropped below.
    cell = jnp.where(alive, cell, n_cells)
    count = jnp.zeros((n_cells + 1,), jnp.int32).at[cell].add(1)[:n_cells]
    passes = min(capacity, n)
    if passes <= MAX_PASSES:
        ids = jnp.arange(n, dtype=jnp.int32)
        columns, taken = [], jnp.zeros((n,), bool)
        for _ in range(passes):
            lowest = jnp.full((n_cells + 1,), n, jnp.int32).at[cell].min(jnp.where(taken, n, ids))
            columns.append(lowest[:n_cells])
            taken = taken | (lowest[cell] == ids)
        # Past N passes every cell is empty.
        columns.extend([jnp.full((n_cells,), n, jnp.int32)] * (capacity - passes))
        members = jnp.stack(columns, axis=1)
    else:
        order = jnp.argsort(cell, stable=True).astype(jnp.int32)
        start = jnp.searchsorted(cell[order], jnp.arange(n_cells, dtype=cell.dtype), side="left")
        slot = jnp.arange(capacity)
        members = jnp.where(slot[None, :] < count[:, None],
                            order[jnp.clip(start[:, None] + slot[None, :], 0, n - 1)], n)
    if return_count:
        return members, jnp.any(count > capacity), jnp.max(count)
    return members, jnp.any(count > capacity)


def compact_flat(mask, capacity: int, *values, empty, return_count: bool = False):
    """Keep the first ``capacity`` entries of flat arrays where mask holds.

    Args: mask [M]; values: arrays [M]; empty: fill value for each output.
    Returns (tuple of [capacity] arrays, overflow bool). A running count gives
    each kept entry its place; one scatter per array puts it there.
    """
    place = jnp.cumsum(mask, dtype=jnp.int32) - 1
    target = jnp.where(mask & (place < capacity), place, capacity)
    out = tuple(
        jnp.full((capacity + 1,), fill, jnp.int32).at[target].set(v.astype(jnp.int32))[:capacity]
        for v, fill in zip(values, empty)
    )
    if return_count:
        return out, place[-1] + 1 > capacity, place[-1] + 1
    return out, place[-1] + 1 > capacity


def particle_pairs(position, radius, alive, grid: Grid, skin: float, capacity: int, return_counts: bool = False,
                   large: "LargeDisks | None" = None):
    """Verlet pairs of disks: (i [capacity], j [capacity], overflow bits), and
    with ``return_counts`` also (fullest cell, pairs found): the room needed.

    large: the slots searched apart (module docstring); their pairs follow
    the others in the list."""
    n = position.shape[0]
    px, _ = grid.padded_shape
    cell = cell_index(position, grid)
    members, cell_overflow, fullest = cell_members(cell, alive, grid, return_count=True)
    # Half stencil: a disk looks in its own cell (partners of higher id only)
    # and in four of its eight neighbour cells; each pair of neighbouring
    # cells is then searched from one side only, so every pair is met once.
    own = members[cell]
    forward = jnp.asarray([dx + px * dy for dx, dy in HALF_STENCIL], dtype=cell.dtype)
    others = members[cell[:, None] + forward[None, :]].reshape(n, -1)
    owner = jnp.arange(n, dtype=jnp.int32)[:, None]
    candidates = jnp.concatenate([jnp.where(own > owner, own, n), others], axis=1)
    safe = jnp.minimum(candidates, n - 1)
    delta = position[safe] - position[:, None, :]
    cutoff = radius[:, None] + radius[safe] + skin
    mask = (candidates < n) & alive[:, None] & (norm2(delta) < cutoff * cutoff)
    owners = jnp.broadcast_to(owner, mask.shape)
    low, high = jnp.minimum(owners, candidates), jnp.maximum(owners, candidates)
    mask, low, high = mask.reshape(-1), low.reshape(-1), high.reshape(-1)
    if large is not None:
        is_large = jnp.asarray(large.mask(n))
        small = ~is_large
        mask = mask & (small[:, None] & small[safe]).reshape(-1)
        big_mask, big_low, big_high = _large_pairs(position, radius, alive, grid, skin, members, cell, large, is_large)
        mask = jnp.concatenate([mask, big_mask])
        low, high = jnp.concatenate([low, big_low]), jnp.concatenate([high, big_high])
    (i, j), overflow, found = compact_flat(mask, capacity, low, high, empty=(n, n), return_count=True)
    flags = (jnp.where(cell_overflow, CELL_OVERFLOW, 0) | jnp.where(overflow, PARTICLE_OVERFLOW, 0)).astype(jnp.int32)
    if return_counts:
        return i, j, flags, (fullest.astype(jnp.int32), found.astype(jnp.int32))
    return i, j, flags


def _large_pairs(position, radius, alive, grid: Grid, skin: float, members, cell, large: LargeDisks, is_large):
    """The pairs of each large disk with every disk in the (2k + 1)^2 cells
    around its own (another large disk only if of higher id): (mask, low,
    high), flat [L (2k + 1)^2 C]."""
    n = position.shape[0]
    px, py = grid.padded_shape
    slots = jnp.asarray(large.slots, jnp.int32)
    k = large.reach
    home = cell[slots]
    steps = jnp.arange(-k, k + 1, dtype=home.dtype)
    dx = jnp.tile(steps, 2 * k + 1)
    dy = jnp.repeat(steps, 2 * k + 1)
    cx = (home % px)[:, None] + dx[None, :]
    cy = (home // px)[:, None] + dy[None, :]
    # Cells past the padded grid's border hold no disk: the corner cell 0 stands in for them.
    near = jnp.where((cx >= 0) & (cx < px) & (cy >= 0) & (cy < py), cx + px * cy, 0)
    candidates = members[near].reshape(slots.shape[0], -1)
    safe = jnp.minimum(candidates, n - 1)
    delta = position[safe] - position[slots][:, None, :]
    cutoff = radius[slots][:, None] + radius[safe] + skin
    mine = slots[:, None]
    mask = ((candidates < n) & (candidates != mine) & (~is_large[safe] | (candidates > mine))
            & alive[slots][:, None] & (norm2(delta) < cutoff * cutoff))
    low, high = jnp.minimum(mine, candidates), jnp.maximum(mine, candidates)
    return mask.reshape(-1), low.reshape(-1), high.reshape(-1)


def wall_pairs(position, radius, alive, wall_start, wall_end, skip_start, skin: float, capacity: int,
               return_count: bool = False, keep=None):
    """Verlet pairs of disks and walls: (i [capacity], wall [capacity], overflow bits).

    Validity at a skipped start vertex is not decided here: it can change as
    the disk moves within the skin, so the step decides it on every contact.
    keep: optional [N, W] bool, pairs listed whatever their distance (a
    contact held from its face after the centre crossed the wall's line,
    see :mod:`jaxdraw.engine.walls`).
    """
    from jaxdraw.engine.walls import closest_point

    w = wall_start.shape[0]
    n = position.shape[0]
    point, _ = closest_point(position[:, None, :], wall_start[None], wall_end[None], skip_start[None])
    delta = point - position[:, None, :]
    reach = radius[:, None] + skin
    near = norm2(delta) < reach * reach
    mask = alive[:, None] & (near if keep is None else near | keep)
    owners = jnp.broadcast_to(jnp.arange(n, dtype=jnp.int32)[:, None], (n, w))
    ids = jnp.broadcast_to(jnp.arange(w, dtype=jnp.int32)[None, :], (n, w))
    (i, k), overflow, found = compact_flat(mask.reshape(-1), capacity, owners.reshape(-1), ids.reshape(-1),
                                           empty=(n, w), return_count=True)
    flags = jnp.where(overflow, WALL_OVERFLOW, 0).astype(jnp.int32)
    if return_count:
        return i, k, flags, found.astype(jnp.int32)
    return i, k, flags


def pair_keys(i, j, n_j: int, n_i=None):
    """One integer per pair, ordered by (i, j); int32 when n_i (the largest
    i, empty entries included) says every key fits, else int64."""
    small = n_i is not None and (n_i + 1) * (n_j + 1) < 2**31
    dtype = jnp.int32 if small else jnp.int64
    return i.astype(dtype) * (n_j + 1) + j.astype(dtype)


def _sorted_with_order(keys, n_keys):
    """(keys sorted, the index [int32] each came from). keys < n_keys.

    Where a key and its index fit in 63 bits together they are packed into
    one int64 and sorted as one array, which XLA's CPU sort does in about
    three quarters of the time of a key-value sort (2.2 against 2.9 ms for the
    pair list of the 7,332-disk peer scene, benchmarks/README.md); the keys
    are unique apart from the empty entries', so the order is the same.
    """
    size = keys.shape[0]
    shift = max(int(size - 1).bit_length(), 1)
    if n_keys is None or not jax.config.jax_enable_x64 or n_keys << shift >= 2**63:
        return jax.lax.sort_key_val(keys, jnp.arange(size, dtype=jnp.int32))
    packed = jnp.sort((keys.astype(jnp.int64) << shift) | jnp.arange(size, dtype=jnp.int64))
    return (packed >> shift).astype(keys.dtype), (packed & ((1 << shift) - 1)).astype(jnp.int32)


def carry_history(old_i, old_j, new_i, new_j, n_j: int, *values, n_i=None):
    """Move per-contact history from an old pair list to a new one, matched by
    (i, j). A pair present in both keeps its values; a new pair starts at 0.
    n_i: the largest disk id in the lists (N, the empty marker), which lets
    the keys be int32 and the sort of the old keys (most of the cost) be a
    sort of one packed array."""
    old_keys = pair_keys(old_i, old_j, n_j, n_i)
    n_keys = None if n_i is None else (n_i + 1) * (n_j + 1)
    sorted_keys, order = _sorted_with_order(old_keys, n_keys)
    new_keys = pair_keys(new_i, new_j, n_j, n_i)
    at = jnp.clip(jnp.searchsorted(sorted_keys, new_keys), 0, old_keys.shape[0] - 1)
    found = (sorted_keys[at] == new_keys) & (new_j < n_j)
    source = order[at]
    return tuple(jnp.where(found, v[source], 0) for v in values)


def starting_capacities(position, radius, skin, wall_start, wall_end, margin: float = 1.5):
    """Pair-list capacities that hold the lists of the initial positions with
    room to spare (host side, numpy and scipy); a denser state later grows them
    through the overflow mechanism. Returns (particle_pairs, wall_pairs)."""
    position = np.asarray(position, float)
    radius = np.asarray(radius, float)
    n = len(position)
    count = len(close_pairs(position, radius, skin)[0])
    walls, row = 0, 0
    if len(wall_start):
        from jaxdraw.engine.walls import segment_distances

        ab = np.asarray(wall_end, float) - np.asarray(wall_start, float)
        gap = segment_distances(position, wall_start, wall_end)
        walls = int(np.sum(gap < radius[:, None] + skin))
        # A settled layer: one row of the smallest disks along one face of
        # every wall (with skin < R no second row comes within reach), which a
        # pile resting on the walls reaches later; at most two walls per disk.
        r_min = float(radius.min()) if n else 1.0
        row = min(int(np.sum(np.linalg.norm(ab, axis=1) / (2 * r_min) + 1)), 2 * n)
    return int(margin * count) + n // 4 + 16, max(int(margin * walls) + n // 50 + 16, row + 16)
