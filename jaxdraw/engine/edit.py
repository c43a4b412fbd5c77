"""Editing a state between chunks (host side): removing disks, spawning new
ones, and completing a state saved by an earlier version.

An edit leaves the lists to be rebuilt before the next step: a removed or
spawned slot's contacts lose their history at once, and the rebuild drops or
finds its pairs.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from jaxdraw.engine import neighbors as nb
from jaxdraw.engine.model import Model, SimulationError
from jaxdraw.engine.state import ContactList, State


def _forget(cl: ContactList, ids, empty, partners_are_disks):
    """Drop the history of every listed contact of the slots ``ids``. The
    entries stay (the list is rebuilt before the next step) but their history
    is zero and their partner is marked empty."""
    gone = jnp.isin(cl.i, ids)
    if partners_are_disks:
        gone = gone | jnp.isin(cl.j, ids)
    return ContactList(cl.i, jnp.where(gone, empty, cl.j), jnp.where(gone, 0, cl.shear), jnp.where(gone, 0, cl.rolling),
                       None if cl.side is None else jnp.where(gone, 0, cl.side))


def remove(model: Model, state: State, ids) -> State:
    """Take disks out of the run (host side): they stop acting, their contact
    history is dropped and removed_time records when."""
    ids = jnp.asarray(ids, jnp.int32)
    return state.replace(
        alive=state.alive.at[ids].set(False),
        removed_time=state.removed_time.at[ids].set(state.time),
        velocity=state.velocity.at[ids].set(0),
        angular_velocity=state.angular_velocity.at[ids].set(0),
        contacts=_forget(state.contacts, ids, model.n, True),
        wall_contacts=_forget(state.wall_contacts, ids, model.walls.count, False) if model.walls is not None else None,
        lists=state.lists.replace(rebuild=jnp.ones((), bool)),
    )


def spawn(model: Model, state: State, ids, position, radius, material) -> State:
    """Bring dead slots ``ids`` to life as new disks at rest (generation of
    fill). The slots start with no contact history; the lists are rebuilt
    before the next step."""
    ids = jnp.asarray(ids, jnp.int32)
    if bool(jnp.any(state.alive[ids])):
        raise SimulationError("spawn: some of the slots are alive")
    # The cells are sized for the radii the scene gave its slots: a larger disk would miss contacts.
    slots = np.asarray(ids).reshape(-1)
    limit = nb.radius_limits(model.grid, model.skin, model.n, model.large)[slots]
    r = np.broadcast_to(np.asarray(radius, float), slots.shape)
    over = r > limit * (1 + 1e-6)
    if np.any(over):
        k = int(np.argmax(over))
        why = ("the scene's largest disks are searched apart; give a larger disk a slot that held one"
               if model.large is not None else
               "the neighbour cells are sized by the scene's largest disk; give the scene a slot of the "
               "largest radius to come, alive or dead, when it is built")
        raise SimulationError(f"spawn: a radius of {float(r[k]):g} m in slot {int(slots[k])}, whose disks may be "
                              f"at most {float(limit[k]):g} m ({why})")
    dtype = model.dtype
    state = state.replace(
        contacts=_forget(state.contacts, ids, model.n, True),
        wall_contacts=_forget(state.wall_contacts, ids, model.walls.count, False) if model.walls is not None else None,
    )
    return state.replace(
        position=state.position.at[ids].set(jnp.asarray(position, dtype)),
        radius=state.radius.at[ids].set(jnp.asarray(radius, dtype)),
        material=state.material.at[ids].set(jnp.asarray(material, jnp.int32)),
        velocity=state.velocity.at[ids].set(0),
        angular_velocity=state.angular_velocity.at[ids].set(0),
        fixed=state.fixed.at[ids].set(False),
        alive=state.alive.at[ids].set(True),
        removed_time=state.removed_time.at[ids].set(jnp.nan),
        lists=state.lists.replace(rebuild=jnp.ones((), bool)),
        position_error=None if state.position_error is None else state.position_error.at[ids].set(0),
    )


def complete_state(model: Model, state: State) -> State:
    """A state saved by an earlier version, with the optional fields this
    model's step carries filled in (their starting values), so that its
    pytree structure is the one the step returns."""
    changes = {}
    wc = state.wall_contacts
    if model.walls is not None and wc is not None and wc.side is None:
        changes["wall_contacts"] = ContactList(wc.i, wc.j, wc.shear, wc.rolling, jnp.zeros_like(wc.shear))
    if model.compensated and state.position_error is None:
        changes["position_error"] = jnp.zeros_like(state.position)
        changes["time_error"] = jnp.zeros_like(state.time)
    if model.displacement_limit is not None and state.limited is None:
        changes["limited"] = jnp.zeros((), jnp.int64)
    return state.replace(**changes) if changes else state

