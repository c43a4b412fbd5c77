"""Forces of one step: disk-disk contacts, disk-wall contacts and parallel bonds.

Each returns (force [N, 2] [N], torque [N] [N m], the new history) for the
particle slots of a :class:`~jaxdraw.engine.model.Model`, from the lists of
the state it is given. The contact law itself is
:func:`jaxdraw.engine.contact.linear_contact` (the same law for disk pairs and
disk-wall contacts); the bond law is :mod:`jaxdraw.engine.bonds`; the wall
geometry (faces, gaps) is :mod:`jaxdraw.engine.walls`.

Sign conventions: a pair (i, j), i < j, has the unit normal n from i to j and
the tangent t = (-n_y, n_x); the force on i is -fn n + fs t and j gets the
opposite force. A wall contact has n from the disk's centre towards the wall.

The contact point, one definition for both kinds of contact (PFC's, Itasca
PFC 4.0 manual, "Contact-Force Update"): it lies in the middle of the
overlap, x_c = x_i + (R_i - U/2) n, for a disk pair and for a disk on a wall
alike, so the shear force's lever arm about a disk's centre is R - U/2 (U the
overlap). The relative velocity of the contact point, and the moment the
shear force puts on the disk, use that arm.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxdraw.engine import bonds, native_pairs
from jaxdraw.engine.contact import linear_contact, safe_sqrt
from jaxdraw.engine.model import Model
from jaxdraw.engine.state import ContactList, Params, State
from jaxdraw.engine.walls import Walls, listed_wall_gaps, surface_velocity, wall_positions


def _props(table, model: Model, mat_i, mat_j):
    """Contact properties for material ids (arrays) or the one uniform pair."""
    index = mat_i * model.n_materials + mat_j
    return {f.name: getattr(table, f.name)[index] for f in dataclasses.fields(table)}


def distance_and_normal(dx, dy):
    """(d, n_x, n_y) of separations (dx, dy): the distance and the unit vector
    components; the zero vector where coincident (finite gradients there)."""
    d = safe_sqrt(dx * dx + dy * dy)
    inv = jnp.where(d > 0, 1 / jnp.where(d > 0, d, 1), 0)
    return d, dx * inv, dy * inv


def _scatter_pairs(n, i, j, fx, fy, torque_i, torque_j=None):
    """Add pair forces to i, and their reactions to j (None for walls):
    force [N, 2], torque [N]. Entries with i (or j) = N are dropped.

    One scalar scatter per component and side: on XLA's CPU backend this is
    faster than scattering stacked [P, 3] rows (0.51 against 0.65 ms per step
    of the 7,332-disk peer scene), and faster without the sorted-index hint.
    """
    def on(values, index):
        return jax.ops.segment_sum(values, index, n)

    fx_total, fy_total, t_total = on(fx, i), on(fy, i), on(torque_i, i)
    if j is not None:
        fx_total, fy_total, t_total = fx_total - on(fx, j), fy_total - on(fy, j), t_total + on(torque_j, j)
    return jnp.stack([fx_total, fy_total], axis=-1), t_total


class ContactForces(NamedTuple):
    """The forces of every entry of one contact list, arrays [P] (the list's
    order; zero where an entry is empty or not touching).

    normal_force: F_n + F_n^d, compression positive [N]; shear_force:
    F_s + F_s^d along t [N]; normal: [P, 2] unit n (pairs: from i to j;
    walls: from the disk's centre towards the wall); arm: R_i - U/2, the
    distance from disk i's centre to the contact point [m]; overlap: U [m];
    touching: [P] bool, U > 0 on a listed entry; spring_shear: the shear
    spring's force F_s (the history stored) [N]; kn, ks: the contact's
    stiffnesses [N/m].
    """

    normal_force: jax.Array
    shear_force: jax.Array
    normal: jax.Array
    arm: jax.Array
    overlap: jax.Array
    touching: jax.Array
    spring_shear: jax.Array
    kn: jax.Array
    ks: jax.Array


def pair_contact_forces(model: Model, table, state: State, mass, mass_per_r2=None):
    """The contact law of every disk pair of ``state.contacts``:
    (:class:`ContactForces`, new ContactList, (torque on i [P], torque on j [P])).

    mass_per_r2: rho pi t of the one material, where the scene has one
    (``model.uniform_material``). :func:`particle_interactions` sums these
    into the disks' forces; :mod:`jaxdraw.engine.contacts` reports them.
    """
    return pair_contact_law(model, table, state.position, state.velocity, state.angular_velocity, state.radius,
                            state.material, state.contacts, mass, mass_per_r2)


def pair_contact_law(model: Model, table, position, velocity, angular_velocity, radius, material, c: ContactList,
                     mass, mass_per_r2=None):
    """:func:`pair_contact_forces` of the disks' arrays (position [N, 2],
    velocity [N, 2], angular velocity [N], radius [N], material [N]) and
    the pair list ``c``: the law itself, which
    :mod:`jaxdraw.engine.native_pairs` also differentiates."""
    n_slots = model.n
    valid = c.j < n_slots
    i = jnp.minimum(c.i, n_slots - 1)
    j = jnp.minimum(c.j, n_slots - 1)
    # The lists hold alive disks only: a disk removed in a step asks for a
    # rebuild before the next one (see make_step), so no alive check is needed.
    active = valid
    x, y = position[:, 0], position[:, 1]
    vx, vy = velocity[:, 0], velocity[:, 1]
    w, r = angular_velocity, radius
    d, nx, ny = distance_and_normal(x[j] - x[i], y[j] - y[i])
    ri, rj = r[i], r[j]
    overlap = jnp.where(active, ri + rj - d, 0)
    dvx, dvy = vx[j] - vx[i], vy[j] - vy[i]
    arm_i = ri - 0.5 * overlap
    arm_j = rj - 0.5 * overlap
    wi, wj = w[i], w[j]
    v_n = dvx * nx + dvy * ny
    v_t = (dvy * nx - dvx * ny) - (wi * arm_i + wj * arm_j)
    if model.uniform_material is not None:
        u = model.uniform_material
        props = _props(table, model, u, u)
    else:
        props = _props(table, model, material[i], material[j])
    if mass_per_r2 is not None:
        # One material: masses scale as R^2, so m_c needs no gathers of its own.
        ri2, rj2 = ri * ri, rj * rj
        m_c = (mass_per_r2 * ri2 * rj2) / jnp.where(ri2 + rj2 > 0, ri2 + rj2, 1)
    else:
        mi, mj = mass[i], mass[j]
        m_c = mi * mj / jnp.where(mi + mj > 0, mi + mj, 1)
    rbar = ri * rj / jnp.where(ri + rj > 0, ri + rj, 1)
    fn, fs, mr, shear, rolling = linear_contact(
        model.physics,
        overlap=overlap,
        v_n=v_n,
        v_t=v_t,
        w_rel=wi - wj,
        shear=c.shear,
        rolling=c.rolling,
        rbar=rbar,
        mass=m_c,
        dt=model.dt,
        **props,
    )
    # Moments about each centre: the shear force acts at the contact point on
    # both disks with the same sense; the rolling moment is M_r on i, -M_r on j.
    torque_i, torque_j = arm_i * fs, arm_j * fs
    if model.physics.rolling:
        torque_i, torque_j = torque_i + mr, torque_j - mr
    forces = ContactForces(fn, fs, jnp.stack([nx, ny], axis=-1), arm_i, overlap, active & (overlap > 0), shear,
                           props["kn"], props["ks"])
    return forces, ContactList(c.i, c.j, shear, rolling), (torque_i, torque_j)


def particle_interactions(model: Model, table, state: State, mass, mass_per_r2=None):
    """Contact forces between disks: (force [N, 2], torque [N], new ContactList).

    mass_per_r2: rho pi t of the one material, where the scene has one
    (``model.uniform_material``).

    Each pair (i, j), i < j, once; the force on i is -fn n + fs t with the
    tangent t = (-n_y, n_x), and j gets the opposite force. With
    ``model.pair_chunks`` > 1 (:data:`jaxdraw.engine.model.PAIR_CHUNKS`)
    the list is cut into that many static chunks, whose forces are summed:
    the same contact law entry by entry (the history bit for bit), the
    forces on the disks summed in another order.
    """
    if native_pairs.uses_native(model):
        # One loop, already split over the CPU's threads: the chunks below are for XLA's own code.
        return native_pairs.pair_forces(model, table, state, mass, mass_per_r2, _pair_law_of_arrays)
    c = state.contacts
    size = c.i.shape[0]
    k = min(model.pair_chunks, size)
    if k <= 1:
        f, contacts, torques = pair_contact_forces(model, table, state, mass, mass_per_r2)
        force, torque = pair_forces_on_disks(model, state, f, torques)
        return force, torque, contacts
    edges = [size * q // k for q in range(k + 1)]
    force = torque = None
    parts = []
    for a, b in zip(edges[:-1], edges[1:]):
        part = state.replace(contacts=jax.tree_util.tree_map(lambda x: x[a:b], c))
        f, contacts, torques = pair_contact_forces(model, table, part, mass, mass_per_r2)
        fc, tc = pair_forces_on_disks(model, part, f, torques)
        force, torque = (fc, tc) if force is None else (force + fc, torque + tc)
        parts.append(contacts)
    joined = jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs), *parts)
    return force, torque, joined


def _pair_law_of_arrays(model: Model, with_mass_per_r2: bool, table, position, velocity, angular_velocity, radius,
                        material, i, j, shear, rolling, mass, mass_per_r2):
    """(force [N, 2], torque [N], new shear [P], new rolling [P]) of the jax.numpy law, from arrays:
    what :mod:`jaxdraw.engine.native_pairs` computes, and differentiates through this function."""
    c = ContactList(i, j, shear, rolling)
    f, new, torques = pair_contact_law(model, table, position, velocity, angular_velocity, radius, material, c,
                                       mass, mass_per_r2[0] if with_mass_per_r2 else None)
    force, torque = pair_forces_on_lists(model, c, f, torques)
    return force, torque, new.shear, new.rolling


def pair_forces_on_disks(model: Model, state: State, f, torques):
    """The force [N, 2] and torque [N] on every disk of the pair forces ``f``
    (:func:`pair_contact_forces`, with its (torque_i, torque_j))."""
    return pair_forces_on_lists(model, state.contacts, f, torques)


def pair_forces_on_lists(model: Model, c: ContactList, f, torques):
    """:func:`pair_forces_on_disks` of the pair list ``c``."""
    fn, fs, nx, ny = f.normal_force, f.shear_force, f.normal[:, 0], f.normal[:, 1]
    fx = -fn * nx - fs * ny
    fy = -fn * ny + fs * nx
    return _scatter_pairs(model.n, c.i, c.j, fx, fy, *torques)


def wall_contact_forces(model: Model, table, state: State, mass, remove_at):
    """The contact law of every disk-wall entry of ``state.wall_contacts``:
    (:class:`ContactForces`, new ContactList, torque on the disk [P]).

    remove_at: [W] time each wall stops acting (``Params.wall_remove_at``).
    """
    walls = model.walls
    c = state.wall_contacts
    n_walls = walls.count
    n_slots = model.n
    i = jnp.minimum(c.i, n_slots - 1)
    k = jnp.minimum(c.j, n_walls - 1)
    a, b = wall_positions(walls, state.time, state.servo)
    pos = state.position[i]
    listed = c.j < n_walls
    gaps = listed_wall_gaps(walls, c, pos, a, b, k)
    d, nx, ny = gaps.gap, gaps.normal[:, 0], gaps.normal[:, 1]
    active = listed & gaps.valid & (state.time < remove_at)[k]  # alive disks only, as above
    side = _pass_faces(walls, c, k, gaps.side, gaps.face, gaps.region)
    wi, ri = state.angular_velocity[i], state.radius[i]
    overlap = jnp.where(active, ri - d, 0)
    arm = ri - 0.5 * overlap  # the contact point at mid-overlap, as for disk pairs (module docstring)
    # The wall's surface velocity at the contact point (its translation alone
    # where no wall rotates or is servo-controlled).
    v_wall = surface_velocity(walls, k, pos + arm[:, None] * gaps.normal, state.time, state.servo)
    dvx = v_wall[:, 0] - state.velocity[i, 0]
    dvy = v_wall[:, 1] - state.velocity[i, 1]
    v_n = dvx * nx + dvy * ny
    v_t = (dvy * nx - dvx * ny) - wi * arm
    mat_i = model.uniform_material if model.uniform_material is not None else state.material[i]
    props = _props(table, model, mat_i, walls.material[k])
    fn, fs, mr, shear, rolling = linear_contact(
        model.physics,
        overlap=overlap,
        v_n=v_n,
        v_t=v_t,
        w_rel=wi if walls.rotation is None else wi - walls.rotation.angular_velocity[k],  # a wall's spin
        shear=c.shear,
        rolling=c.rolling,
        rbar=ri,
        mass=mass[i],
        dt=model.dt,
        **props,
    )
    torque = arm * fs + mr if model.physics.rolling else arm * fs
    forces = ContactForces(fn, fs, jnp.stack([nx, ny], axis=-1), arm, overlap, active & (overlap > 0), shear,
                           props["kn"], props["ks"])
    return forces, ContactList(c.i, c.j, shear, rolling, jnp.where(listed, side, 0)), torque


def wall_interactions(model: Model, table, state: State, mass, remove_at, wall_force=False):
    """Contact forces from walls: (force [N, 2], torque [N], new ContactList),
    and with ``wall_force`` the force [W, 2] the disks put on each segment.

    remove_at: [W] time each wall stops acting (``Params.wall_remove_at``).
    """
    f, contacts, torque = wall_contact_forces(model, table, state, mass, remove_at)
    force, torque, *on_walls = wall_forces_on_disks(model, state, f, torque, wall_force)
    return (force, torque, contacts, *on_walls)


def wall_forces_on_disks(model: Model, state: State, f, torque, wall_force=False):
    """The force [N, 2] and torque [N] on every disk of the wall forces ``f``
    (:func:`wall_contact_forces`), and with ``wall_force`` the force [W, 2]
    the disks put on each segment."""
    fn, fs, nx, ny = f.normal_force, f.shear_force, f.normal[:, 0], f.normal[:, 1]
    fx, fy = -fn * nx - fs * ny, -fn * ny + fs * nx
    c = state.wall_contacts
    force, torque = _scatter_pairs(model.n, c.i, None, fx, fy, torque)
    if wall_force:
        # The reaction on each segment (empty entries, j = W, dropped).
        n_walls = model.walls.count
        on_walls = -jax.ops.segment_sum(jnp.stack([fx, fy], axis=-1), c.j, n_walls + 1)[:n_walls]
        return force, torque, on_walls
    return force, torque


def _pass_faces(walls: Walls, c: ContactList, k, side, face, region):
    """The face each wall contact stores for the next step (jaxdraw.engine.walls):
    over the interior, the face used; at a vertex shared with the next or
    previous segment of the polyline, the face of the disk's contact with
    that segment if the disk is over its interior, else the face held so far;
    at a free end point, the side the disk is on. The wall list is sorted by
    (disk, wall), so a disk's contact with a given segment is found by binary
    search."""
    if walls.previous is None:
        return face
    n_walls = walls.count
    keys = c.i * (n_walls + 1) + c.j

    def partner(segment):
        query = c.i * (n_walls + 1) + segment
        at = jnp.clip(jnp.searchsorted(keys, query), 0, keys.shape[0] - 1)
        return at, (keys[at] == query) & (segment < n_walls) & (c.j < n_walls)

    before, has_before = partner(walls.previous[k])
    after, has_after = partner(walls.following[k])
    from_before = (region == -1) & has_before & (region[before] == 0) & (face[before] != 0)
    from_after = (region == 1) & has_after & (region[after] == 0) & (face[after] != 0)
    shared = ((region == -1) & (walls.previous[k] < n_walls)) | ((region == 1) & (walls.following[k] < n_walls))
    held = jnp.where(shared & (side != 0), side, face)
    return jnp.where(from_before, face[before], jnp.where(from_after, face[after], held))


def bond_interactions(model: Model, params: Params, state: State):
    """Parallel-bond forces: (force [N, 2], torque [N], new BondState)."""
    i, j = (jnp.asarray(p) for p in model.bond_pairs)
    x, v, w, r = state.position, state.velocity, state.angular_velocity, state.radius
    new, f_i, m_i, f_j, m_j, _, _ = bonds.update_bonds(
        state.bonds, params.bonds, x[i], x[j], v[i], v[j], w[i], w[j], r[i], r[j], model.dt, model.thickness
    )
    force, torque = bonds.apply_bond_forces(i, j, f_i, m_i, f_j, m_j, model.n)
    return force, torque, new

