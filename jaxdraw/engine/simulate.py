"""Building a scene's step function, rolling it out, and running it: the
engine's public face.

Callers use ``jaxdraw.engine.simulate.X``; each idea lives in its own module:

* :mod:`jaxdraw.engine.model`: :func:`build` turns a
  :class:`~jaxdraw.engine.scene.Scene` into a :class:`Simulation`: a static
  :class:`Model` (sizes, capacities, geometry, which physics is on), the
  differentiable :class:`~jaxdraw.engine.state.Params` and an initial
  :class:`~jaxdraw.engine.state.State`; also :func:`estimate_dt`,
  :func:`deepest_overlap`, :func:`initial_state` and :class:`SimulationError`.
* :mod:`jaxdraw.engine.step`: :func:`make_step` returns the pure step
  ``step(params, state) -> state``. Only the physics the scene uses is traced
  into it: walls, sinks, bonds, rolling resistance, dashpots and local
  damping each appear only when the scene has them. :func:`mass_and_inertia`.
* :mod:`jaxdraw.engine.interactions`: the forces of disk pairs, disk-wall
  contacts and bonds that the step sums.
* :mod:`jaxdraw.engine.lists`: :func:`rebuild_lists`, :func:`needs_rebuild`
  and :func:`grow`, the Verlet lists' upkeep.
* :mod:`jaxdraw.engine.energy`: :func:`kinetic_energy`,
  :func:`gravitational_energy`, :func:`elastic_energy`.
* :mod:`jaxdraw.engine.rollout`: :func:`rollout` scans the step for a fixed
  number of steps, optionally with ``jax.checkpoint`` on segments so that
  reverse-mode memory grows with the number of segments rather than of steps;
  :func:`advance_steps`, :func:`make_advance` and :class:`Frame` do the same
  steps for speed.
* :mod:`jaxdraw.engine.edit`: :func:`remove`, :func:`spawn` and
  :func:`complete_state` edit a state between chunks.
* :mod:`jaxdraw.engine.runner`: :func:`run` is the host loop: it scans in
  chunks (:class:`Runner`), records frames, grows any overflowing buffer and
  redoes the chunk, and stops with a clear :class:`SimulationError` on
  non-finite values or disks leaving the domain (:func:`check_state`).
"""

from __future__ import annotations

from jaxdraw.engine.edit import complete_state, remove, spawn
from jaxdraw.engine.energy import elastic_energy, gravitational_energy, kinetic_energy
from jaxdraw.engine.interactions import bond_interactions, particle_interactions, wall_interactions
from jaxdraw.engine.lists import grow, needs_rebuild, rebuild_lists
from jaxdraw.engine.model import (
    AUTO_DISPLACEMENT_LIMIT,
    AUTO_OVERLAP_THRESHOLD,
    DTYPES,
    Model,
    Simulation,
    SimulationError,
    build,
    deepest_overlap,
    estimate_dt,
    initial_state,
)
from jaxdraw.engine.native_pairs import law_in_use
from jaxdraw.engine.rollout import Frame, advance_steps, make_advance, rollout
from jaxdraw.engine.runner import Runner, RunProgress, RunResult, RunStopped, check_state, run
from jaxdraw.engine.step import make_step, mass_and_inertia

__all__ = [
    "RunProgress",
    "RunStopped",
    "AUTO_DISPLACEMENT_LIMIT",
    "AUTO_OVERLAP_THRESHOLD",
    "DTYPES",
    "Frame",
    "Model",
    "RunResult",
    "Runner",
    "Simulation",
    "SimulationError",
    "advance_steps",
    "bond_interactions",
    "build",
    "check_state",
    "complete_state",
    "deepest_overlap",
    "elastic_energy",
    "estimate_dt",
    "gravitational_energy",
    "grow",
    "initial_state",
    "kinetic_energy",
    "law_in_use",
    "make_advance",
    "make_step",
    "mass_and_inertia",
    "needs_rebuild",
    "particle_interactions",
    "rebuild_lists",
    "remove",
    "rollout",
    "run",
    "spawn",
    "wall_interactions",
]
