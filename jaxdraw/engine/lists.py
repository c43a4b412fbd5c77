"""Keeping the Verlet lists: rebuilding them, knowing when to, and growing them.

The search itself is :mod:`jaxdraw.engine.neighbors`; here its lists enter a
:class:`~jaxdraw.engine.state.State`, with each contact's history carried over
and the bookkeeping (:class:`~jaxdraw.engine.state.ListKeeping`) updated.
:func:`rebuild_lists` and :func:`needs_rebuild` run inside the compiled step;
:func:`grow` runs on the host, after a chunk whose lists overflowed, and
:func:`fit` on the host where a list holds far more room than it has needed.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxdraw.engine import native_lists
from jaxdraw.engine import neighbors as nb
from jaxdraw.engine.contact import safe_sqrt
from jaxdraw.engine.model import Model
from jaxdraw.engine.state import ContactList, State
from jaxdraw.engine.vec2 import norm2
from jaxdraw.engine.walls import listed_wall_gaps, wall_positions


def rebuild_lists(model: Model, state: State) -> State:
    """Rebuild the Verlet lists from the current positions, keeping contact history."""
    x = jax.lax.stop_gradient(state.position)
    old = state.contacts
    if native_lists.uses_native(model):
        i, j, flags, (fullest, found), (shear, rolling) = native_lists.pair_list(
            model, x, state.radius, state.alive, old.i, old.j, (old.shear, old.rolling))
    else:
        i, j, flags, (fullest, found) = nb.particle_pairs(
            x, state.radius, state.alive, model.grid, model.skin, model.neighbor_capacity, return_counts=True,
            large=model.large)
        shear, rolling = nb.carry_history(old.i, old.j, i, j, model.n, old.shear, old.rolling, n_i=model.n)
    wall_found = jnp.zeros((), jnp.int32)
    changes = dict(contacts=ContactList(i, j, shear, rolling))
    if model.walls is not None:
        a, b = wall_positions(model.walls, state.time, state.servo)
        wold = state.wall_contacts
        # A contact whose disk is within reach of its own face stays listed
        # even when the centre is past the wall's line (farther than R + skin
        # from the segment on the other side).
        n_walls = model.walls.count
        oi, ok = jnp.minimum(wold.i, model.n - 1), jnp.minimum(wold.j, n_walls - 1)
        listed = listed_wall_gaps(model.walls, wold, x[oi], a, b, ok)
        old_side = listed.side
        held = (wold.j < n_walls) & (old_side != 0) & (listed.gap < 0)
        keep = jnp.zeros((model.n + 1, n_walls + 1), bool).at[wold.i, wold.j].max(held)[:model.n, :n_walls]
        wi, wk, wflags, wall_found = nb.wall_pairs(
            x, state.radius, state.alive, a, b, model.walls.skip_start, model.skin, model.wall_capacity,
            return_count=True, keep=keep)
        wshear, wrolling, wside = nb.carry_history(wold.i, wold.j, wi, wk, model.walls.count, wold.shear,
                                                   wold.rolling, old_side, n_i=model.n)
        # A new pair's side is 0: its first step takes the face the disk is on.
        changes["wall_contacts"] = ContactList(wi, wk, wshear, wrolling, wside)
        flags = flags | wflags
    lists = state.lists
    return state.replace(
        lists=lists.replace(
            reference_position=state.position,
            reference_time=state.time,
            rebuild=jnp.zeros((), bool),
            overflow=lists.overflow | flags,
            rebuilds=lists.rebuilds + 1,
            needed=jnp.maximum(lists.needed, jnp.stack([fullest, found, wall_found])),
        ),
        **changes,
    )


def needs_rebuild(model: Model, state: State):
    """True when a disk may have come within reach of one not in its list."""
    lists = state.lists
    delta = state.position - lists.reference_position
    moved = safe_sqrt(jnp.max(jnp.where(state.alive, norm2(delta), 0)))
    need = lists.rebuild | (2 * moved > model.skin)
    if model.walls is not None and model.max_wall_speed > 0:
        need = need | (moved + model.max_wall_speed * (state.time - lists.reference_time) > model.skin)
    return need


def grow(model: Model, state: State) -> tuple[Model, State]:
    """Enlarge every buffer whose overflow bit is set; the lists are rebuilt
    before the next step, with their history carried over."""
    bits = nb.Overflow(int(state.lists.overflow))
    needed = [int(v) for v in np.asarray(state.lists.needed)]

    def larger(capacity, need, margin):
        # At least 1.5x, and enough for what the last rebuild asked for.
        return max(int(math.ceil(capacity * 1.5)) + 1, int(math.ceil(need * margin)) + 1)

    changes = {}
    if nb.Overflow.CELL in bits:
        g = model.grid
        changes["grid"] = dataclasses.replace(g, cell_capacity=larger(g.cell_capacity, needed[0], 1.0))
    if nb.Overflow.PARTICLE in bits:
        changes["neighbor_capacity"] = larger(model.neighbor_capacity, needed[1], 1.25)
    if nb.Overflow.WALL in bits:
        changes["wall_capacity"] = larger(model.wall_capacity, needed[2], 1.25)
    new_model = model.replace(**changes)

    def widen(cl: ContactList, capacity, empty):
        extra = capacity - cl.i.shape[0]
        if extra <= 0:
            return cl
        pad = lambda a, v: jnp.concatenate([a, jnp.full((extra,), v, a.dtype)])
        return ContactList(pad(cl.i, model.n), pad(cl.j, empty), pad(cl.shear, 0), pad(cl.rolling, 0),
                           None if cl.side is None else pad(cl.side, 0))

    new_state = state.replace(
        contacts=widen(state.contacts, new_model.neighbor_capacity, model.n),
        wall_contacts=widen(state.wall_contacts, new_model.wall_capacity, model.walls.count) if model.walls is not None else None,
        lists=state.lists.replace(rebuild=jnp.ones((), bool), overflow=jnp.zeros((), jnp.int32)),
    )
    return new_model, new_state


# fit: a disk-pair list holding more than FIT_ABOVE x the most room a rebuild
# has needed is cut to FIT_MARGIN x that (1.25, the margin grow gives).
FIT_ABOVE = 1.5
FIT_MARGIN = 1.25


def fit(model: Model, state: State, above: float = FIT_ABOVE, margin: float = FIT_MARGIN) -> tuple[Model, State]:
    """Cut the disk-pair list to ``margin`` x the most room a rebuild has
    needed (``state.lists.needed``), where its capacity is more than
    ``above`` x that; else (model, state) unchanged. Host side.

    Every step works on every entry of the list, empty or not, so an
    oversized list costs time in proportion (a growth by half leaves one
    half empty; the paper scene's draw held 36,737 entries where no rebuild
    had needed more than 23,868). A rebuilt list holds its entries first
    and nothing is dropped (entries past the cut are checked empty), so the
    run goes on as it would have, bit for bit: the forces are summed over
    the same entries in the same order. The new shape compiles once.
    """
    needed = int(np.asarray(state.lists.needed)[1])
    capacity = model.neighbor_capacity
    target = int(math.ceil(needed * margin)) + 1
    if needed <= 0 or capacity <= above * needed or target >= capacity:
        return model, state
    c = state.contacts
    if np.any(np.asarray(c.j)[target:] < model.n):
        return model, state
    cut = lambda a: None if a is None else a[:target]
    contacts = ContactList(cut(c.i), cut(c.j), cut(c.shear), cut(c.rolling), cut(c.side))
    return model.replace(neighbor_capacity=target), state.replace(contacts=contacts)
