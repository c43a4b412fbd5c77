"""Neighbour search: the Verlet lists against brute force, overflow flags and
their recovery by the host loop, contact history across rebuilds, and a step
that compiles once.

The lists are flat pair lists: ``i [P]``, ``j [P]``, each disk pair once
with i < j, sorted by i, kept entries first; empty entries hold i = N and
j = N (disks) or W (walls). The helpers turn them into sets of pairs after
checking that format.
"""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from conftest import ore, scene_of, tol, wall
from jaxdraw.engine import neighbors as nb
from jaxdraw.engine import runner, simulate
from jaxdraw.engine.scene import walls_from_polylines
from jaxdraw.engine.state import ContactList

DT = {"float32": np.float32, "float64": np.float64}


# ------------------------------------------------------------------ helpers


def random_disks(seed, n=240, dtype=np.float64):
    """Polydisperse disks in and around the unit square: some dead, some outside
    the grid's domain (close pairs among them, pairs straddling its edge), some
    coincident, and a dense cluster."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0.0, 1.0, (n, 2))
    radius = rng.uniform(0.01, 0.035, n)
    # a dense cluster, so rows hold several neighbours
    pos[:40] = rng.uniform(0.4, 0.55, (40, 2))
    # outside the domain: far away, just outside each edge, beyond a corner
    pos[40:50] = rng.uniform(-3.0, -2.9, (10, 2))  # close pairs far outside
    pos[50:60, 0] = rng.uniform(-0.06, 0.0, 10)  # left of the edge ...
    pos[60:70, 0] = rng.uniform(0.0, 0.04, 10)  # ... and right of it
    pos[50:70, 1] = rng.uniform(0.3, 0.4, 20)
    pos[70:80] = 1.0 + rng.uniform(0.0, 0.05, (10, 2))
    pos[80:85, 1] = rng.uniform(5.0, 5.02, 5)
    # coincident disks (also one coincident pair outside the domain)
    pos[85:90] = pos[90:95]
    pos[95] = pos[41]
    alive = rng.random(n) > 0.15
    alive[85:96] = True
    return pos.astype(dtype), radius.astype(dtype), alive


def brute_pairs(pos, radius, alive, skin, rel):
    """(certain, ambiguous) sets of (i, j): |x_i - x_j| < R_i + R_j + skin, i != j,
    both alive. Pairs within a relative `rel` of the cutoff are ambiguous (the
    list may round either way there)."""
    x = np.asarray(pos, np.float64)
    r = np.asarray(radius, np.float64)
    d2 = np.sum((x[:, None] - x[None]) ** 2, axis=-1)
    c2 = (r[:, None] + r[None] + skin) ** 2
    ok = alive[:, None] & alive[None] & ~np.eye(len(x), dtype=bool)
    certain = ok & (d2 < c2 * (1 - rel))
    unsure = ok & (np.abs(d2 - c2) <= c2 * rel)
    return set(zip(*np.nonzero(certain))), set(zip(*np.nonzero(unsure)))


def occupancy(pos, alive, grid):
    """Largest number of alive disks in one cell (the grid's clipping rule)."""
    x = np.asarray(pos, np.float64)
    ix = np.clip(np.floor((x[:, 0] - grid.origin[0]) / grid.cell_size), 0, grid.nx - 1)
    iy = np.clip(np.floor((x[:, 1] - grid.origin[1]) / grid.cell_size), 0, grid.ny - 1)
    _, counts = np.unique(np.stack([ix, iy], 1)[alive], axis=0, return_counts=True)
    return int(counts.max())


# ------------------------------------------------------------ pair lists

particle_pairs = jax.jit(nb.particle_pairs, static_argnames=("grid", "skin", "capacity", "large"))
wall_pairs = jax.jit(nb.wall_pairs, static_argnames=("skin", "capacity"))
carry_history = jax.jit(nb.carry_history, static_argnums=(4,))


def pairs_of(i, j, n, empty, disks):
    """The set of (i, j) in a pair list, after checking its format; for disks
    both orders, (i, j) and (j, i)."""
    i, j = np.asarray(i), np.asarray(j)
    used = j != empty
    assert np.all(used[: used.sum()]), "kept entries come first"
    assert np.all(i[~used] == n) and np.all((i[used] >= 0) & (i[used] < n)) and np.all((j >= 0) & (j <= empty))
    if not disks:
        assert np.all(np.diff(i[used]) >= 0), "wall pairs sorted by disk"
    keys = list(zip(i[used].tolist(), j[used].tolist()))
    assert len(set(keys)) == len(keys), "duplicate entries"
    if disks:
        assert all(a < b for a, b in keys), "each disk pair once, i < j"
        return set(keys) | {(b, a) for a, b in keys}
    return set(keys)


def need(pairs, disks):
    """Entries a pair list needs for a set of pairs (both orders for disks)."""
    return len(pairs) // 2 if disks else len(pairs)


def capacity_of(cl):
    """A ContactList's capacity, after checking its shapes."""
    assert cl.i.shape == cl.j.shape == cl.shear.shape == cl.rolling.shape and cl.i.ndim == 1
    return cl.i.shape[0]


def contact_map(cl, empty):
    """{(i, j): (shear, rolling)} of the listed contacts; also checks that
    empty entries carry no history."""
    i, j = np.asarray(cl.i), np.asarray(cl.j)
    shear, rolling = np.asarray(cl.shear), np.asarray(cl.rolling)
    used = j != empty
    assert not np.any(shear[~used]) and not np.any(rolling[~used])
    return {(int(a), int(b)): (fs, mr) for a, b, fs, mr in zip(i[used], j[used], shear[used], rolling[used])}


# One grid, skin and set of capacities for the exact-list tests, so that each
# precision compiles the search once. Cutoffs are at most 2 * 0.035 + SKIN.
SKIN, K, KW = 0.012, 1024, 512
GRID = nb.Grid.covering((0.0, 0.0, 1.0, 1.0), 0.085, cell_capacity=64)


def search(pos, radius, alive, grid=GRID, capacity=K, large=None):
    """(set of pairs, both orders; overflow bits) of the particle search."""
    i, j, flags = particle_pairs(jnp.asarray(pos), jnp.asarray(radius), jnp.asarray(alive), grid=grid, skin=SKIN,
                                 capacity=capacity, large=large)
    assert i.shape == j.shape == (capacity,) and i.dtype == j.dtype == flags.dtype == jnp.int32
    return pairs_of(i, j, len(pos), len(pos), disks=True), int(flags)


def search_walls(pos, radius, alive, w, capacity=KW):
    """(set of (disk, wall); overflow bits) of the wall search."""
    dtype = pos.dtype
    i, k, flags = wall_pairs(jnp.asarray(pos), jnp.asarray(radius), jnp.asarray(alive),
                             jnp.asarray(w["wall_start"], dtype), jnp.asarray(w["wall_end"], dtype),
                             jnp.asarray(w["wall_skip_start"]), skin=SKIN, capacity=capacity)
    assert i.shape == k.shape == (capacity,) and i.dtype == k.dtype == flags.dtype == jnp.int32
    return pairs_of(i, k, len(pos), len(w["wall_start"]), disks=False), int(flags)


def rel_for(precision):
    return tol(precision, 1e-5, 1e-12)


def random_walls(seed):
    """Polylines (shared vertices, one closed loop) and a degenerate segment."""
    rng = np.random.default_rng(seed)
    lines = []
    for _ in range(4):
        pts = np.cumsum(rng.uniform(-0.3, 0.3, (4, 2)), axis=0) + rng.uniform(0.2, 0.8, 2)
        lines.append({"points": pts, "material": 0})
    lines.append({"points": [[0.2, 0.2], [0.5, 0.25], [0.35, 0.6], [0.2, 0.2]], "material": 0})
    lines.append({"points": [[0.7, 0.7], [0.7, 0.7]], "material": 0})
    return walls_from_polylines(lines)


def brute_walls(pos, radius, alive, a, b, skin, rel):
    """(certain, ambiguous) sets of (i, w): distance from disk i to segment w
    (closest point as in jaxdraw.engine.walls.closest_point) below R_i + skin."""
    x = np.asarray(pos, np.float64)[:, None]
    a, b = np.asarray(a, np.float64)[None], np.asarray(b, np.float64)[None]
    ab = b - a
    l2 = np.sum(ab * ab, -1)
    s = np.clip(np.sum((x - a) * ab, -1) / np.where(l2 > 0, l2, 1), 0, 1)
    d2 = np.sum((a + s[..., None] * ab - x) ** 2, -1)
    c2 = (np.asarray(radius, np.float64)[:, None] + skin) ** 2
    certain = alive[:, None] & (d2 < c2 * (1 - rel))
    unsure = alive[:, None] & (np.abs(d2 - c2) <= c2 * rel)
    return set(zip(*np.nonzero(certain))), set(zip(*np.nonzero(unsure)))


def valid_wall_contacts(pos, radius, alive, a, b, skip_start, rel):
    """(i, w) where disk i touches segment w at a point that counts (not a
    start vertex owned by the previous segment)."""
    x = np.asarray(pos, np.float64)[:, None]
    a, b = np.asarray(a, np.float64)[None], np.asarray(b, np.float64)[None]
    ab = b - a
    l2 = np.sum(ab * ab, -1)
    s = np.clip(np.sum((x - a) * ab, -1) / np.where(l2 > 0, l2, 1), 0, 1)
    d2 = np.sum((a + s[..., None] * ab - x) ** 2, -1)
    valid = ~(np.asarray(skip_start)[None] & (s <= 0))
    touch = alive[:, None] & valid & (d2 < (np.asarray(radius, np.float64)[:, None] ** 2) * (1 - rel))
    return set(zip(*np.nonzero(touch)))


# ---------------------------------------------------- 1. particle lists


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_particle_list_equals_brute_force(precision, seed):
    pos, radius, alive = random_disks(seed, dtype=DT[precision])
    certain, unsure = brute_pairs(pos, radius, alive, SKIN, rel_for(precision))
    assert len(certain) > 600 and need(certain | unsure, True) <= K
    assert (85, 90) in certain and (41, 95) in certain  # coincident disks
    assert occupancy(pos, alive, GRID) <= GRID.cell_capacity
    got, flags = search(pos, radius, alive)
    assert flags == 0
    assert certain <= got, f"missing pairs: {sorted(certain - got)[:10]}"
    assert got <= certain | unsure, f"extra pairs: {sorted(got - certain - unsure)[:10]}"
    assert len(unsure) <= 4
    dead = set(np.flatnonzero(~alive).tolist())
    assert dead and not any(i in dead or j in dead for i, j in got)


@pytest.mark.parametrize("seed", [0, 1])
def test_particle_list_with_a_few_large_disks_equals_brute_force(precision, seed):
    """Six disks twice the largest of the rest, searched apart in cells sized by
    the rest: in the dense cluster, two side by side, one outside the domain,
    one dead. The list is the brute-force one, each pair once."""
    pos, radius, alive = random_disks(seed, n=400, dtype=DT[precision])
    big = np.array([3, 5, 120, 121, 200, 41])
    radius[big] = 0.07
    pos[121] = pos[120] + np.asarray([0.1, 0.03], pos.dtype)
    alive[big] = True
    alive[200] = False
    r_small = nb.split_radius(radius)
    assert r_small == pytest.approx(float(np.max(np.delete(radius, big))))
    grid = nb.Grid.covering((0.0, 0.0, 1.0, 1.0), 2 * r_small + SKIN, cell_capacity=24)
    large = nb.LargeDisks(np.flatnonzero(radius > r_small).astype(np.int32), r_small,
                          int(np.ceil((2 * 0.07 + SKIN) / grid.cell_size)))
    assert list(large.slots) == sorted(big.tolist()) and large.reach == 2
    certain, unsure = brute_pairs(pos, radius, alive, SKIN, rel_for(precision))
    with_large = {p for p in certain if p[0] in big or p[1] in big}
    assert len(with_large) > 40 and (120, 121) in certain and not any(200 in p for p in certain)
    assert occupancy(pos, alive, grid) <= grid.cell_capacity
    got, flags = search(pos, radius, alive, grid=grid, capacity=K, large=large)
    assert flags == 0
    assert certain <= got, f"missing pairs: {sorted(certain - got)[:10]}"
    assert got <= certain | unsure, f"extra pairs: {sorted(got - certain - unsure)[:10]}"
    # without the split, the same grid misses pairs of the large disks
    missed, _ = search(pos, radius, alive, grid=grid, capacity=K)
    assert certain - missed and (certain - missed) <= with_large


def test_split_radius_only_for_a_few_much_larger_disks():
    r = np.full(1000, 0.008)
    assert nb.split_radius(r) is None  # one size
    assert nb.split_radius(np.linspace(0.005, 0.02, 1000)) is None  # a spread, no few outliers
    r[:50] = 0.015
    assert nb.split_radius(r) == 0.008  # 5 % of the disks, 1.9 times larger
    r[:51] = 0.015
    assert nb.split_radius(r) is None  # more than 5 %
    r[:50], r[50] = 0.0099, 0.008
    assert nb.split_radius(r) is None  # only 1.24 times larger


def test_particle_list_when_every_disk_is_outside_the_grid():
    """A one-cell grid far from the disks: all are clipped into edge cells and the
    list is still complete."""
    pos, radius, alive = random_disks(3)
    certain, unsure = brute_pairs(pos, radius, alive, SKIN, rel_for("float64"))
    grid = nb.Grid.covering((10.0, 10.0, 10.01, 10.01), 0.085, cell_capacity=len(pos))
    assert (grid.nx, grid.ny) == (1, 1)
    got, flags = search(pos, radius, alive, grid=grid)
    assert flags == 0
    assert certain <= got <= certain | unsure


@pytest.mark.parametrize("seed", [0, 4])
def test_cell_members_are_each_cells_lowest_ids(seed):
    """Every cell lists its alive disks' C lowest ids in increasing order, N
    after them, whatever C is beside the fullest cell (a stable sort of the
    disks by cell, worked in numpy), on either path (passes, or a sort past
    MAX_PASSES); its count says when one held more."""
    pos, radius, alive = random_disks(seed)
    n = len(pos)
    cell = np.asarray(nb.cell_index(jnp.asarray(pos), GRID))
    cells = np.prod(GRID.padded_shape)
    fullest = np.bincount(cell[alive], minlength=cells).max()
    assert fullest >= 4 and not alive.all()
    # below, at and above the fullest cell; past MAX_PASSES (the sort); and, for the first 20 disks
    # (a cluster of them in one cell), past N (N passes, the rest of the columns empty)
    cases = [(n, c) for c in (1, fullest - 1, fullest, fullest + 3, nb.MAX_PASSES + 5)] + [(20, 25)]
    for m, c in cases:
        grid = nb.Grid(GRID.origin, GRID.cell_size, GRID.nx, GRID.ny, int(c))
        members, overflow, most = nb.cell_members(jnp.asarray(cell[:m]), jnp.asarray(alive[:m]), grid,
                                                  return_count=True)
        expected = np.full((cells, c), m)
        for k in range(cells):
            ids = np.flatnonzero((cell[:m] == k) & alive[:m])[:c]
            expected[k, :len(ids)] = ids
        np.testing.assert_array_equal(np.asarray(members), expected)
        most_expected = np.bincount(cell[:m][alive[:m]], minlength=cells).max()
        assert bool(overflow) == (most_expected > c) and int(most) == most_expected
    assert most_expected >= 2  # the 20 disks share a cell: the N passes had something to take


def test_a_cell_holds_what_its_area_packs_but_never_more_than_every_slot():
    """The default cell capacity is the area rule (cell area over the smallest disk's, + 2) up to the
    number of slots: a flat surface made of one disk 1000 times a small one's radius sizes one cell of
    20 m for disks of 1 cm (1.27 million by area), which then holds two."""
    r = 0.01
    materials = (ore(kn=5e7, ks=5e7), ore(name="big", kn=5e7, ks=5e7))
    flat = scene_of(materials, dict(position=[[0.0, 1.2 * r], [0.0, -1000 * r]], radius=[r, 1000 * r],
                                    material=["ore", "big"], fixed=[False, True]), [],
                    domain=(-2.0, -2.0, 2.0, 2.0), skin=0.5 * r)
    assert simulate.build(flat).model.grid.cell_capacity == 2
    model = simulate.build(settling_scene("float64")).model
    g, radius = model.grid, np.asarray(settling_scene("float64").radius)
    assert g.cell_capacity == int(np.ceil(g.cell_size ** 2 / (np.pi * radius.min() ** 2))) + 2 < model.n


def test_lists_hold_every_contact_after_half_a_skin(precision):
    """Every contact that a disk can make after moving less than skin / 2 is in
    the list built before the move (disks and walls, polyline vertices included)."""
    rng = np.random.default_rng(7)
    pos, radius, alive = random_disks(7, dtype=DT[precision])
    w = random_walls(7)
    n = len(pos)
    # disks about a contact's distance from the shared polyline vertices
    vertices = w["wall_start"][w["wall_skip_start"]]
    picks = rng.choice(np.arange(100, n), size=(len(vertices), 4), replace=False)
    for v, rows in zip(vertices, picks):
        angle = rng.uniform(0, 2 * np.pi, len(rows))
        reach = radius[rows] + rng.uniform(-0.3, 0.8, len(rows)) * SKIN
        pos[rows] = v + reach[:, None] * np.stack([np.cos(angle), np.sin(angle)], 1)
        alive[rows] = True
    got, flags = search(pos, radius, alive)
    got_w, wflags = search_walls(pos, radius, alive, w)
    assert flags == 0 and wflags == 0
    touched, touched_w = set(), set()
    for _ in range(20):
        u = rng.normal(size=(n, 2))
        u *= (0.499 * SKIN * rng.random(n) / np.linalg.norm(u, axis=1))[:, None]
        moved = pos + u
        d2 = np.sum((moved[:, None] - moved[None]) ** 2, -1)
        touch = alive[:, None] & alive[None] & ~np.eye(n, dtype=bool) & (d2 < (radius[:, None] + radius[None]) ** 2)
        touched |= set(zip(*np.nonzero(touch)))
        touched_w |= valid_wall_contacts(moved, radius, alive, w["wall_start"], w["wall_end"], w["wall_skip_start"], 1e-6)
    assert len(touched) > 50 and len(touched_w) > 10
    assert touched <= got, sorted(touched - got)[:10]
    assert touched_w <= got_w, f"wall contacts missing from the list: {sorted(touched_w - got_w)[:10]}"


def test_wall_list_near_a_shared_vertex(precision):
    """A disk resting just before the shared vertex of a flat two-segment floor
    lists the second segment too: it touches that segment's interior after a
    move far shorter than skin / 2."""
    dtype = DT[precision]
    r = 0.01
    w = walls_from_polylines([{"points": [[-1.0, 0.0], [0.0, 0.0], [1.0, 0.0]], "material": 0}])
    assert list(w["wall_skip_start"]) == [False, True]
    pos = np.array([[-0.001, r - 1e-4]], dtype)
    got, flags = search_walls(pos, np.array([r], dtype), np.ones(1, bool), w, capacity=2)
    assert flags == 0
    assert got == {(0, 0), (0, 1)}
    moved = pos + np.array([[0.0015, 0.0]], dtype)
    assert (0, 1) in valid_wall_contacts(moved, [r], np.ones(1, bool), w["wall_start"], w["wall_end"], w["wall_skip_start"], 0.0)


# -------------------------------------------------------- 2. wall lists


@pytest.mark.parametrize("seed", [0, 1])
def test_wall_list_equals_brute_force(precision, seed):
    pos, radius, alive = random_disks(seed, dtype=DT[precision])
    w = random_walls(seed)
    assert w["wall_skip_start"].any() and not w["wall_skip_start"].all()
    certain, unsure = brute_walls(pos, radius, alive, w["wall_start"], w["wall_end"], SKIN, rel_for(precision))
    assert len(certain) > 50 and need(certain | unsure, False) <= KW
    assert max(np.bincount([i for i, _ in certain])) >= 2  # disks near two or more walls
    got, flags = search_walls(pos, radius, alive, w)
    assert flags == 0
    assert certain <= got, f"missing: {sorted(certain - got)[:10]}"
    assert got <= certain | unsure, f"extra: {sorted(got - certain - unsure)[:10]}"
    # every valid contact (skip_start semantics of closest_point) is listed
    valid = valid_wall_contacts(pos, radius, alive, w["wall_start"], w["wall_end"], w["wall_skip_start"], rel_for(precision))
    assert valid and valid <= got


# ------------------------------------------------------------ 3. overflow


def test_overflow_flags_and_nothing_dropped_silently():
    """Each buffer one too small sets its bit; exactly large enough sets none and
    the list is exact; whatever is listed under an overflow is a true pair."""
    pos, radius, alive = random_disks(4)
    certain, unsure = brute_pairs(pos, radius, alive, SKIN, rel_for("float64"))
    assert not unsure
    k_need = need(certain, True)
    c_need = occupancy(pos, alive, GRID)
    assert c_need >= 4 and k_need >= 6

    def grid(c):
        return nb.Grid(GRID.origin, GRID.cell_size, GRID.nx, GRID.ny, c)

    cases = [  # (cell capacity, list capacity, expected bits)
        (64, k_need - 1, nb.PARTICLE_OVERFLOW),
        (64, k_need, 0),
        (c_need, K, 0),
        (c_need - 1, K, nb.CELL_OVERFLOW),
    ]
    for c, k, bits in cases:
        got, flags = search(pos, radius, alive, grid=grid(c), capacity=k)
        assert flags == bits, (c, k)
        assert got <= certain
        if bits == 0:
            assert got == certain
        else:
            assert got != certain  # something was left out, and the flag says so
    # walls
    w = random_walls(4)
    wc, wu = brute_walls(pos, radius, alive, w["wall_start"], w["wall_end"], SKIN, rel_for("float64"))
    assert not wu
    kw_need = need(wc, False)
    assert kw_need >= 2
    for kw, bits in ((kw_need - 1, nb.WALL_OVERFLOW), (kw_need, 0)):
        got, flags = search_walls(pos, radius, alive, w, capacity=kw)
        assert flags == bits
        assert got <= wc and (got == wc) == (bits == 0)


def test_rebuild_sets_overflow_bits_in_the_state():
    """rebuild_lists ORs the search's bits into the state; grow enlarges exactly
    the flagged buffers, widens the lists and asks for a rebuild."""
    scene = settling_scene("float64", neighbor_capacity=1, cell_capacity=1, wall_capacity=1)
    sim = simulate.build(scene)
    squeezed = sim.state.replace(position=sim.state.position * 0.5)  # closer together, nearer the corner
    state = jax.jit(functools.partial(simulate.rebuild_lists, sim.model))(squeezed)
    assert int(state.overflow) == nb.CELL_OVERFLOW | nb.PARTICLE_OVERFLOW | nb.WALL_OVERFLOW
    model, grown = simulate.grow(sim.model, state)
    assert model.neighbor_capacity > 1 and model.wall_capacity > 1 and model.grid.cell_capacity > 1
    assert capacity_of(grown.contacts) == model.neighbor_capacity
    assert capacity_of(grown.wall_contacts) == model.wall_capacity
    assert int(grown.overflow) == 0 and bool(grown.rebuild)
    # the widened lists keep their entries and history
    assert contact_map(grown.contacts, model.n) == contact_map(state.contacts, model.n)
    # only the flagged buffer grows
    model2, _ = simulate.grow(sim.model, state.replace(overflow=jnp.int32(nb.WALL_OVERFLOW)))
    assert (model2.neighbor_capacity, model2.grid.cell_capacity) == (1, 1) and model2.wall_capacity > 1


# ------------------------------------------------------ 4. carry_history


def random_list(rng, n, n_j, size, keys, dtype):
    """A pair list of `size` entries holding `keys` in random places, with
    random history; two more entries hold a disk whose partner was forgotten
    (j empty, zero history, as simulate.remove leaves them)."""
    i = np.full(size, n, np.int32)
    j = np.full(size, n_j, np.int32)
    places = rng.permutation(size)[: len(keys)]
    for p, (a, b) in zip(places, keys):
        i[p], j[p] = a, b
    forgotten = np.setdiff1d(np.arange(size), places)[:2]
    i[forgotten] = rng.integers(0, n, len(forgotten))
    values = np.zeros((2, size), dtype)
    values[:, places] = rng.normal(size=(2, len(keys)))
    return i, j, values, {k: tuple(values[:, p]) for p, k in zip(places, keys)}


@pytest.mark.parametrize("disks", [True, False])
def test_carry_history_matches_by_id(precision, disks):
    """Whatever the order of either list, a contact in both keeps its values and
    a new one starts at zero (disk pairs, and disk-wall pairs)."""
    rng = np.random.default_rng(int(disks))
    dtype = DT[precision]
    n, n_j = 40, (40 if disks else 9)
    universe = [(a, b) for a in range(n) for b in range(n_j) if (a < b or not disks)]
    pick = rng.permutation(len(universe))
    old_keys = [universe[k] for k in pick[:150]]
    new_keys = [universe[k] for k in pick[90:250]]  # 60 kept, 100 new
    oi, oj, old_values, old_table = random_list(rng, n, n_j, 200, old_keys, dtype)
    ni, nj, _, _ = random_list(rng, n, n_j, 260, new_keys, dtype)
    shear, rolling = carry_history(oi, oj, ni, nj, n_j, jnp.asarray(old_values[0]), jnp.asarray(old_values[1]))
    assert shear.dtype == rolling.dtype == dtype and shear.shape == rolling.shape == (260,)
    have = contact_map(ContactList(jnp.asarray(ni), jnp.asarray(nj), shear, rolling), n_j)
    assert set(have) == set(new_keys)
    kept = 0
    for key, value in have.items():
        if key in old_table:
            assert value == old_table[key], key
            kept += 1
        else:
            assert value == (0, 0), key
    assert kept == 60


# --------------------------------------- 5. history across rebuilds in a run


def sliding_scene(precision):
    """A disk sliding (and rolling) on top of a fixed disk, and one sliding on a floor."""
    r, g = 0.01, 9.81
    m = ore(friction=0.3, rolling_resistance=0.05)
    w = wall(friction=0.3, rolling_resistance=0.05)
    mass = m.density * np.pi * r**2
    sink_pp = mass * g / (m.kn / 2)
    sink_pw = mass * g / (m.kn * w.kn / (m.kn + w.kn))
    return scene_of(
        [m, w],
        {"position": [[0.0, 0.1], [0.0, 0.1 + 2 * r - sink_pp], [0.3, r - sink_pw]], "radius": r, "material": "ore",
         "velocity": [[0.0, 0.0], [0.05, 0.0], [0.3, 0.0]], "angular_velocity": [0.0, -2.0, 0.0],
         "fixed": [True, False, False]},
        [{"points": [[-1.0, 0.0], [1.0, 0.0]], "material": "wall"}],
        precision=precision, gravity=(0.0, -g), skin=0.02, domain=(-1.0, -0.1, 1.0, 0.3),
    )


def test_history_survives_a_forced_rebuild(precision):
    sim = simulate.build(sliding_scene(precision))
    model = sim.model
    n, n_walls = model.n, model.walls.count
    step = simulate.make_step(model)

    @jax.jit
    def probe(params, state):
        state = simulate.rollout(step, params, state, 150)[0]
        rebuilt = simulate.rebuild_lists(model, state)
        return state, rebuilt, step(params, state), step(params, state.replace(rebuild=jnp.ones((), bool)))

    state, rebuilt, a, b = probe(sim.params, sim.state)
    assert int(state.rebuilds) == 1  # the big skin: only the initial build so far
    before = contact_map(state.contacts, n)
    before_w = contact_map(state.wall_contacts, n_walls)
    assert abs(before[(0, 1)][0]) > 0 and abs(before[(0, 1)][1]) > 0
    assert abs(before_w[(2, 0)][0]) > 0
    # right before and right after a rebuild: the same history, contact by contact
    assert int(rebuilt.rebuilds) == 2 and int(rebuilt.overflow) == 0
    assert contact_map(rebuilt.contacts, n) == before
    assert contact_map(rebuilt.wall_contacts, n_walls) == before_w
    # and a step after a forced rebuild equals a step without one
    assert int(b.rebuilds) == int(a.rebuilds) + 1
    for f in ("position", "velocity", "angular_velocity"):
        np.testing.assert_array_equal(np.asarray(getattr(a, f)), np.asarray(getattr(b, f)))
    assert contact_map(a.contacts, n) == contact_map(b.contacts, n)
    assert contact_map(a.wall_contacts, n_walls) == contact_map(b.wall_contacts, n_walls)


def settling_scene(precision, n_side=6, **settings):
    """n_side**2 polydisperse frictional disks thrown into a box (a U polyline
    with a vertex in its floor).

    They start apart: no two within a cutoff, one per cell, at most one wall
    within reach; they collide, pile up and touch the box's corners later.
    """
    rng = np.random.default_rng(11)
    r = rng.uniform(0.008, 0.011, n_side * n_side)
    gx, gy = np.meshgrid(np.arange(n_side), np.arange(n_side))
    pos = np.stack([gx.ravel() * 0.031 + 0.018, gy.ravel() * 0.031 + 0.02], 1) + rng.uniform(-0.0005, 0.0005, (len(r), 2))
    vel = rng.uniform(-0.4, 0.4, (len(r), 2)) + [0.0, -0.6]
    settings.setdefault("domain", (-0.05, -0.05, 0.25, 0.25))
    return scene_of(
        [ore(friction=0.5, rolling_resistance=0.1, normal_damping=0.3), wall(friction=0.4, rolling_resistance=0.1)],
        {"position": pos, "radius": r, "material": "ore", "velocity": vel,
         "angular_velocity": rng.uniform(-5, 5, len(r))},
        [{"points": [[0.0, 0.2], [0.0, 0.0], [0.08, 0.0], [0.19, 0.0], [0.19, 0.2]], "material": "wall"}],
        precision=precision, gravity=(0.0, -9.81), local_damping=0.3, **settings,
    )


# capacities that hold the settling scene's lists all along
AMPLE = dict(neighbor_capacity=240, cell_capacity=12, wall_capacity=60)


def test_frequent_rebuilds_do_not_change_a_run():
    """A skin of 1/50 of a radius rebuilds the lists hundreds of times; the run,
    and the contact history at every step, match a run with a skin of two radii.

    (The rebuilds reorder the entries, so sums round differently; the piling
    disks amplify that chaotically, from about 1e-16 at step 3600 to 1e-10 at
    step 5000, hence the length of this run.)"""
    n_steps = 4000

    def observe(s):
        return {
            "touching": jnp.sum(s.contacts.shear != 0) + jnp.sum(s.wall_contacts.shear != 0),
            "shear": jnp.sum(jnp.abs(s.contacts.shear)) + jnp.sum(jnp.abs(s.wall_contacts.shear)),
            "rolling": jnp.sum(jnp.abs(s.contacts.rolling)) + jnp.sum(jnp.abs(s.wall_contacts.rolling)),
        }

    def final(skin):
        sim = simulate.build(settling_scene("float64", skin=skin, **AMPLE))
        go = jax.jit(lambda p, s: simulate.rollout(simulate.make_step(sim.model), p, s, n_steps, observe=observe))
        state, obs = go(sim.params, sim.state)
        return sim, state, jax.tree_util.tree_map(np.asarray, obs)

    sim_s, small, obs_s = final(0.0002)
    sim_l, large, obs_l = final(0.02)
    assert int(small.overflow) == 0 and int(large.overflow) == 0
    assert int(large.rebuilds) <= 30 and int(small.rebuilds) > 20 * int(large.rebuilds)
    # the disks collided, with friction, with each other and the walls
    assert obs_l["touching"].max() >= 10 and np.mean(obs_l["touching"] > 0) > 0.3
    assert np.max(np.abs(large.position - sim_l.state.position)) > 0.02
    for f, scale in (("position", 0.1), ("velocity", 1.0), ("angular_velocity", 100.0)):
        x, y = np.asarray(getattr(small, f)), np.asarray(getattr(large, f))
        np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-9 * scale, err_msg=f)
    np.testing.assert_array_equal(obs_s["touching"], obs_l["touching"])
    for f in ("shear", "rolling"):
        np.testing.assert_allclose(obs_s[f], obs_l[f], rtol=0, atol=1e-9 * obs_l[f].max(), err_msg=f)


# ----------------------------------------- 6. overflow recovered by the host loop


def test_overflow_is_recovered_by_the_host_loop(monkeypatch):
    """Buffers of one entry, 25 disks thrown into a box, two chunks: each chunk
    that overflows is redone with larger buffers (each regrowth recompiles, so
    the scene is small), and the run equals one with ample buffers."""
    grown_at = []
    grow = runner.grow

    def spy(model, state):
        grown_at.append((int(state.step), int(state.overflow)))
        return grow(model, state)

    monkeypatch.setattr(runner, "grow", spy)
    kw = dict(n_side=5, duration=0.03, output_interval=0.0075, skin=0.004)
    tight = simulate.run(settling_scene("float64", neighbor_capacity=1, cell_capacity=1, wall_capacity=1, **kw),
                         progress=False, chunk_steps=610)
    ample = simulate.run(settling_scene("float64", **AMPLE, **kw), progress=False, chunk_steps=610)
    assert ample.summary["buffer_regrowths"] == 0
    assert tight.summary["buffer_regrowths"] == len(grown_at) > 0
    # chunks after the first were redone, and every kind of buffer overflowed
    assert any(step > 0 for step, _ in grown_at)
    bits = functools.reduce(lambda a, b: a | b, (f for _, f in grown_at))
    assert bits == nb.CELL_OVERFLOW | nb.PARTICLE_OVERFLOW | nb.WALL_OVERFLOW
    for key in ("neighbor_capacity", "wall_capacity", "cell_capacity"):
        assert tight.summary[key] > 1
    # the same frames, none from an overflowed attempt, and the same motion
    assert tight.summary["frames"] == ample.summary["frames"] == len(tight.time) == tight.position.shape[0]
    assert tight.summary["steps"] == ample.summary["steps"] == int(tight.state.step)
    np.testing.assert_array_equal(tight.time, ample.time)
    np.testing.assert_allclose(tight.position, ample.position, rtol=0, atol=1e-11)
    np.testing.assert_allclose(tight.velocity, ample.velocity, rtol=0, atol=1e-9)
    np.testing.assert_allclose(tight.angular_velocity, ample.angular_velocity, rtol=0, atol=1e-7)
    np.testing.assert_allclose(tight.kinetic_energy, ample.kinetic_energy, rtol=1e-9)
    # the disks moved and collided (all start falling; only contacts turn them
    # upwards): the comparison is not of a static or free-flying scene
    assert np.all(ample.velocity[0, :, 1] < 0) and np.any(ample.velocity[1:, :, 1] > 0.05)
    assert np.max(np.abs(ample.position[-1] - ample.position[0])) > 0.01


def test_overflow_bits_carry_their_messages_to_the_host():
    """The bits are one IntFlag, under their old names too; a run whose
    buffers may not grow stops with the messages of the bits that were set."""
    assert (nb.CELL_OVERFLOW, nb.PARTICLE_OVERFLOW, nb.WALL_OVERFLOW) == (1, 2, 4)
    assert nb.CELL_OVERFLOW is nb.Overflow.CELL and nb.WALL_OVERFLOW is nb.Overflow.WALL
    assert nb.Overflow(0).describe() == "no overflow"
    both = nb.Overflow(nb.CELL_OVERFLOW | nb.WALL_OVERFLOW).describe()
    assert both == nb.Overflow.CELL.message + "; " + nb.Overflow.WALL.message
    assert "cell_capacity" in both and "wall_capacity" in both and "neighbor_capacity" not in both
    row = scene_of([ore()], {"position": [[0.0, 0.0], [0.021, 0.0], [0.042, 0.0]], "radius": 0.01},
                   neighbor_capacity=1, cell_capacity=12, duration=0.01)  # two pairs for one entry
    sim = simulate.build(row)
    host = simulate.Runner(sim.model, sim.params, 50, 2, max_regrowths=0)
    with pytest.raises(simulate.SimulationError, match=r"after 0 regrowths: the disk-pair list .*neighbor_capacity\)$"):
        host.advance(sim.state, 2)


# --------------------------------------------------------- 7. compile once


def test_step_compiles_once_for_new_values():
    """float32, where a stray float64 or weak type would change the state's types."""
    sim = simulate.build(settling_scene("float32", n_side=4))
    raw = simulate.make_step(sim.model)
    traces = []

    def counted(params, state):
        traces.append(1)
        return raw(params, state)

    step = jax.jit(counted)
    rng = np.random.default_rng(0)
    state = sim.state
    signature = jax.tree_util.tree_map(jax.typeof, state)
    for k in range(4):
        state = step(sim.params, state)
        assert jax.tree_util.tree_map(jax.typeof, state) == signature, "the step changes the state's types"
    # new values of the same shapes: positions, a dead disk, a forced rebuild, new parameters
    dtype = state.position.dtype
    state = state.replace(
        position=state.position + jnp.asarray(rng.uniform(-1e-4, 1e-4, state.position.shape), dtype),
        alive=state.alive.at[3].set(False),
        rebuild=jnp.ones((), bool),
    )
    params = sim.params.replace(
        materials=jax.tree_util.tree_map(lambda a: a * 1.1 if jnp.issubdtype(a.dtype, jnp.floating) else a, sim.params.materials),
        gravity=sim.params.gravity * 0.5,
    )
    for k in range(3):
        state = step(params, state)
    assert int(state.rebuilds) >= 2
    assert len(traces) == 1
    assert step._cache_size() == 1


def test_starting_wall_capacity_holds_a_layer_settled_on_the_walls():
    """Disks that start in mid-air and later lie in a row along a box's floor
    and up its sides: the wall list sized at the start already holds them."""
    r, skin = 0.01, 0.005
    width, height = 1.0, 0.5
    starts = np.array([[0.0, 0.0], [width, 0.0], [width, height], [0.0, height]])
    ends = np.roll(starts, -1, axis=0)
    up_in_the_air = np.stack(np.meshgrid(np.linspace(0.1, 0.9, 20), np.linspace(0.2, 0.3, 5)), -1).reshape(-1, 2)
    radius = np.full(len(up_in_the_air), r)
    _, capacity = nb.starting_capacities(up_in_the_air, radius, skin, starts, ends)
    # A settled layer: the 100 disks side by side on the floor (they fill 2 m of its 1 m, so
    # the rest climb the walls in rows of touching disks).
    floor = [[r + 2 * r * k, r] for k in range(int(width / (2 * r)))]
    left = [[r, 3 * r + 2 * r * k] for k in range(25)]
    right = [[width - r, 3 * r + 2 * r * k] for k in range(100 - len(floor) - 25)]
    settled = np.asarray(floor + left + right)
    assert len(settled) == len(up_in_the_air)
    *_, found = nb.wall_pairs(jnp.asarray(settled), jnp.asarray(radius), jnp.ones(len(radius), bool),
                           jnp.asarray(starts), jnp.asarray(ends), jnp.zeros(4, bool), skin=skin,
                           capacity=10_000, return_count=True)
    assert 100 < int(found) <= capacity


@pytest.mark.parametrize("skin", [0.0, 0.003])
def test_host_close_pairs_equal_brute_force(skin):
    rng = np.random.default_rng(4)
    x = rng.uniform(0, 0.2, (300, 2))
    r = rng.uniform(0.004, 0.008, 300)
    i, j, gap = nb.close_pairs(x, r, skin)
    d = np.linalg.norm(x[:, None] - x[None], axis=-1) - r[:, None] - r[None]
    bi, bj = np.nonzero(np.triu(d < skin, k=1))
    assert len(bi) > 20
    assert set(zip(i.tolist(), j.tolist())) == set(zip(bi.tolist(), bj.tolist()))
    assert np.all(i < j)
    np.testing.assert_allclose(gap, d[i, j], rtol=0, atol=1e-15)
    assert len(nb.close_pairs(x[:1], r[:1])[0]) == 0


# ----------------------------------------- 7. an oversized pair list cut to fit


def test_fit_cuts_an_oversized_pair_list_and_the_run_goes_on_bit_for_bit(precision):
    """A pair list far larger than the settling scene needs is cut to a margin
    over the most a rebuild needed; the two runs go on the same to the last bit."""
    from jaxdraw.engine import lists

    sim = simulate.build(settling_scene(precision, **AMPLE | {"neighbor_capacity": 600}))
    model = sim.model

    def run(model, state, n):
        go = jax.jit(lambda p, s: simulate.rollout(simulate.make_step(model), p, s, n)[0])
        return go(sim.params, state)

    unfitted, state = lists.fit(model, sim.state)  # no rebuild has counted its pairs yet
    assert unfitted is model and state is sim.state and int(sim.state.needed[1]) == 0
    state = run(model, sim.state, 3000)
    needed = int(state.needed[1])
    assert 20 < needed < 600 / 1.5 and int(state.overflow) == 0
    fitted, cut = lists.fit(model, state, margin=2.0)  # room for the pile to close up
    assert fitted.neighbor_capacity == int(np.ceil(2.0 * needed)) + 1 == cut.contacts.i.shape[0]
    assert all(getattr(fitted, f.name) is getattr(model, f.name) for f in dataclasses.fields(model)
               if f.name != "neighbor_capacity")
    assert lists.fit(fitted, cut, above=2.5)[0] is fitted  # within 2.5x of it: left alone
    a, b = run(model, state, 2000), run(fitted, cut, 2000)
    assert int(b.overflow) == 0 and int(b.rebuilds) > int(cut.rebuilds)
    assert len(contact_map(b.contacts, model.n)) > 20
    for f in ("position", "velocity", "angular_velocity"):
        np.testing.assert_array_equal(np.asarray(getattr(a, f)), np.asarray(getattr(b, f)), err_msg=f)
    assert contact_map(a.contacts, model.n) == contact_map(b.contacts, model.n)


def test_a_run_with_its_largest_disk_searched_apart_is_the_run_without(precision):
    """One disk of the settling scene 1.7 times the size of the rest: the model
    sizes its cells by the rest and searches that disk apart; over 2,000
    steps of piling the run equals one whose cells fit the largest disk, to
    rounding (the pairs are listed in another order), and a dead slot of the
    small ones cannot be given a large disk."""
    from jaxdraw.engine.model import SimulationError

    scene = settling_scene(precision, **AMPLE)
    radius = scene.radius.copy()
    radius[7] = 0.0185
    scene = dataclasses.replace(scene, radius=radius)
    sim = simulate.build(scene)
    model = sim.model
    assert model.large is not None and list(model.large.slots) == [7] and model.large.reach == 2
    assert model.grid.cell_size == pytest.approx(2 * np.delete(radius, 7).max() + model.skin)
    whole = model.replace(large=None, grid=nb.Grid.covering(model.domain, 2 * 0.0185 + model.skin, 12))

    def run(m):
        go = jax.jit(lambda p, s: simulate.rollout(simulate.make_step(m), p, s, 2000)[0])
        return go(sim.params, sim.state)

    a, b = run(model), run(whole)
    assert int(a.overflow) == 0 and int(b.overflow) == 0 and int(a.rebuilds) > 5
    touching = {p for p in contact_map(a.contacts, model.n)}
    assert any(7 in p for p in touching)
    for f, scale in (("position", 0.1), ("velocity", 1.0), ("angular_velocity", 100.0)):
        np.testing.assert_allclose(np.asarray(getattr(a, f)), np.asarray(getattr(b, f)), rtol=0,
                                   atol=tol(precision, 1e-4, 1e-9) * scale, err_msg=f)
    dead = simulate.remove(model, a, [3, 7])
    with pytest.raises(SimulationError, match="searched apart"):
        simulate.spawn(model, dead, [3], [[0.1, 0.15]], [0.0185], [0])
    assert bool(simulate.spawn(model, dead, [7], [[0.1, 0.15]], [0.0185], [0]).alive[7])
