"""The disk-pair Verlet search as one compiled loop on the CPU (``native/pair_search.cc``, through XLA's FFI).

:func:`jaxdraw.engine.neighbors.particle_pairs` and :func:`~jaxdraw.engine.neighbors.carry_history` build
the pair list with scatters, a dense candidate table [N, 5 C] and a sort of the old list's keys; the
compiled search makes the same list, entry for entry, with a counting pass over the disks and one over
the old list (benchmarks/README.md has the measurements). It returns, for each new entry, the old entry of
the same pair; the history is gathered from it here, so that its derivatives are those of a gather.

It runs where the pair law runs as the compiled loop (:func:`jaxdraw.engine.native_pairs.uses_native`:
``JAXDRAW_PAIR_LAW``, ``Model.pair_law``), for scenes whose disks are all searched in one grid (no
:class:`~jaxdraw.engine.neighbors.LargeDisks`); the jax.numpy search otherwise.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxdraw.engine import native_pairs
from jaxdraw.engine import neighbors as nb
from jaxdraw.engine.model import Model

__all__ = ["pair_list", "uses_native"]


def uses_native(model: Model) -> bool:
    """Whether a rebuild of ``model`` traced now searches the disk pairs with the compiled loop."""
    return model.large is None and native_pairs.uses_native(model)


def pair_list(model: Model, position, radius, alive, old_i, old_j, old_values):
    """The new disk-pair list and its carried history, as :func:`jaxdraw.engine.neighbors.particle_pairs`
    (``return_counts=True``) and :func:`~jaxdraw.engine.neighbors.carry_history` give them.

    position: [N, 2] (no derivatives flow through the search); old_i, old_j: the old list [P_old];
    old_values: arrays [P_old] to carry (shear, rolling). Returns (i, j, flags, (fullest, found),
    carried values). Raises :class:`~jaxdraw.engine.native_pairs.NativeBuildError` where the library
    cannot be had."""
    reason = native_pairs.available()
    if reason is not None:
        raise native_pairs.NativeBuildError(reason)
    grid = model.grid
    capacity = model.neighbor_capacity
    dtype = np.dtype(position.dtype)
    p_old = old_i.shape[0]
    out = (jax.ShapeDtypeStruct((capacity,), jnp.int32),) * 3 + (jax.ShapeDtypeStruct((3,), jnp.int32),)
    call = jax.ffi.ffi_call(native_pairs.SEARCH_TARGETS[dtype], out, vmap_method="sequential")
    i, j, source, counts = call(
        jax.lax.stop_gradient(position), jax.lax.stop_gradient(radius).astype(dtype), alive.astype(bool),
        old_i.astype(jnp.int32), old_j.astype(jnp.int32),
        origin_x=float(grid.origin[0]), origin_y=float(grid.origin[1]), cell_size=float(grid.cell_size),
        nx=np.int64(grid.nx), ny=np.int64(grid.ny), cell_capacity=np.int64(grid.cell_capacity),
        skin=float(model.skin), cell_overflow_bit=np.int64(nb.CELL_OVERFLOW),
        particle_overflow_bit=np.int64(nb.PARTICLE_OVERFLOW))
    kept = source < p_old
    at = jnp.minimum(source, p_old - 1)
    carried = tuple(jnp.where(kept, v[at], jnp.zeros((), v.dtype)) for v in old_values)
    index = old_i.dtype
    return i.astype(index), j.astype(index), counts[0], (counts[1], counts[2]), carried
