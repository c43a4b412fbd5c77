"""A scene's static model, its parameters and its initial state.

:func:`build` turns a :class:`~jaxdraw.engine.scene.Scene` into a :class:`Simulation`:
a static :class:`Model` (sizes, capacities, geometry, which physics is on),
the differentiable :class:`~jaxdraw.engine.state.Params` and an initial
:class:`~jaxdraw.engine.state.State`. The time step is chosen here, from the
critical estimate of :mod:`jaxdraw.engine.integrate` (:func:`estimate_dt`), and
so is the displacement limit of a scene with deep initial overlaps
(:func:`deepest_overlap`).
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
from typing import Optional

import jax.numpy as jnp
import numpy as np

from jaxdraw.engine import neighbors as nb
from jaxdraw.engine.bonds import BondParams, bond_geometry, init_bond_state
from jaxdraw.engine.contact import ContactPhysics
from jaxdraw.engine.integrate import critical_time_step
from jaxdraw.engine.materials import MaterialParams, in_series
from jaxdraw.engine.particles import disk_inertia, disk_mass
from jaxdraw.engine.scene import Scene, SceneError
from jaxdraw.engine.state import ContactList, ListKeeping, Params, State
from jaxdraw.engine.servo import initial_servo_state
from jaxdraw.engine.walls import Rotation, Servo, Walls, segment_distances
from jaxdraw.engine.walls import neighbours as wall_neighbours

DTYPES = {"float32": jnp.float32, "float64": jnp.float64}


class SimulationError(RuntimeError):
    """A run that cannot go on (non-finite state, disks escaping, energy growth)."""


# Static chunks of the pair list in every built model (Model.pair_chunks;
# jaxdraw.engine.interactions.particle_interactions). One: 4 chunks ran whole
# runs of the peer scene faster at 2,028 and 7,332 disks on a 2-core machine
# and slower at 9,594 and 29,718 (benchmarks/README.md, "What was tried").
PAIR_CHUNKS = 1

# The pair law a step uses (Model.pair_law; jaxdraw.engine.native_pairs): "auto" (the compiled loop
# on the CPU where it builds, else jax.numpy), "native" (the loop, or an error) or "xla" (jax.numpy).
PAIR_LAWS = ("auto", "native", "xla")


def requested_pair_law() -> str:
    """The pair law ``$JAXDRAW_PAIR_LAW`` asks for (default ``auto``); ValueError where it is misspelt."""
    choice = os.environ.get("JAXDRAW_PAIR_LAW", "auto").strip().lower() or "auto"
    if choice not in PAIR_LAWS:
        raise ValueError(f"JAXDRAW_PAIR_LAW={choice!r}: expected one of {', '.join(PAIR_LAWS)}")
    return choice


@dataclasses.dataclass(frozen=True, eq=False)
class Model:
    """The static structure of a scene: fixed when the step is built."""

    n: int
    dt: float
    thickness: float
    dtype: object
    n_materials: int
    uniform_material: Optional[int]
    physics: ContactPhysics
    local_damping: bool
    grid: nb.Grid
    skin: float
    neighbor_capacity: int
    wall_capacity: int
    walls: Optional[Walls]
    max_wall_speed: float
    sinks: tuple
    bond_pairs: Optional[tuple]  # (i [B], j [B]) numpy int arrays
    domain: tuple
    # Kahan-compensated positions and clock (float32 runs; jaxdraw.engine.integrate).
    compensated: bool = False
    # Translation per step capped at this fraction of each radius (None: no cap).
    displacement_limit: Optional[float] = None
    # The pair list's static chunks, each its own chain of contact law and scatter (PAIR_CHUNKS above).
    pair_chunks: int = 1
    # Which code runs the disk-pair law (PAIR_LAWS above).
    pair_law: str = "auto"
    # The few much larger disks, searched apart (jaxdraw.engine.neighbors; None: cells fit the largest).
    large: Optional[nb.LargeDisks] = None

    def replace(self, **changes) -> "Model":
        return dataclasses.replace(self, **changes)


@dataclasses.dataclass(frozen=True)
class Simulation:
    model: Model
    params: Params
    state: State
    dt_critical: float


def _used_materials(scene: Scene) -> np.ndarray:
    ids = set(np.unique(scene.material).tolist()) | set(np.unique(scene.wall_material).tolist())
    return np.asarray(sorted(ids), dtype=int)


def estimate_dt(scene: Scene, extra_materials=()) -> float:
    """Critical time step of :mod:`jaxdraw.engine.integrate` for the scene's disks."""
    if scene.n_particles == 0:
        return math.inf
    mats = scene.materials
    kn = np.asarray([m.kn for m in mats], float)
    ks = np.asarray([m.ks for m in mats], float)
    density = np.asarray([m.density for m in mats], float)
    partners = np.unique(np.concatenate([_used_materials(scene), np.asarray(extra_materials, int)]))
    mat = scene.material
    kn_i = np.max(np.asarray(in_series(kn[mat][:, None], kn[partners][None, :])), axis=1)
    ks_i = np.max(np.asarray(in_series(ks[mat][:, None], ks[partners][None, :])), axis=1)
    mass = disk_mass(scene.radius, density[mat], scene.thickness)
    inertia = disk_inertia(mass, scene.radius)
    rolling = any(mats[k].rolling_resistance > 0 for k in partners)
    bt = br = None
    if scene.bonds is not None and scene.bonds.count:
        b = scene.bonds
        r1, r2 = scene.radius[b.i], scene.radius[b.j]
        _, area, inertia_b = (np.asarray(a) for a in bond_geometry(r1, r2, b.radius_multiplier, scene.thickness))
        kt = (b.normal_stiffness + b.shear_stiffness) * area
        bt = np.zeros(scene.n_particles)
        br = np.zeros(scene.n_particles)
        for ends in (b.i, b.j):
            np.add.at(bt, ends, kt)
            np.add.at(br, ends, b.normal_stiffness * inertia_b + b.shear_stiffness * area * scene.radius[ends] ** 2)
    return critical_time_step(mass, inertia, scene.radius, kn_i, ks_i, rolling, bt, br)


def _domain(scene: Scene):
    if scene.domain is not None:
        return tuple(float(v) for v in scene.domain)
    xmin, ymin, xmax, ymax = scene.bounding_box()
    for s in scene.sinks:
        xmin, ymin, xmax, ymax = min(xmin, s[0]), min(ymin, s[1]), max(xmax, s[2]), max(ymax, s[3])
    pad = max(0.05 * max(xmax - xmin, ymax - ymin), 10 * float(np.max(scene.radius, initial=0.0)))
    return (xmin - pad, ymin - pad, xmax + pad, ymax + pad)


def build(scene: Scene, *, materials_for_fill=()) -> Simulation:
    """Compile-ready model, parameters and initial state of a scene."""
    if scene.precision not in DTYPES:
        raise SceneError("simulation.precision", f"must be 'float32' or 'float64', got {scene.precision!r}")
    dtype = DTYPES[scene.precision]
    n0 = scene.n_particles
    n = int(scene.capacity or n0)
    if n < n0:
        raise SceneError("simulation.capacity", f"{n} is fewer than the {n0} particles of the scene")
    if n == 0:
        raise SceneError("particles", "the scene has no particles")
    dt_crit = estimate_dt(scene, materials_for_fill)
    if not dt_crit > 0:
        raise SceneError("simulation.dt", f"the critical time step estimate is {dt_crit:g} s; check the materials' kn, ks and density and the radii")
    if scene.dt == "auto":
        dt = scene.dt_safety * dt_crit
        if scene.dt_safety > 1:
            warnings.warn(
                f"dt_safety = {scene.dt_safety:g} puts dt above the critical estimate {dt_crit:.3e} s; "
                "the run may become unstable", stacklevel=2)
        if scene.output_interval >= dt and math.isfinite(dt):
            # A whole number of steps per output interval, so frames fall on it
            # (an interval shorter than the step records every step instead).
            dt = scene.output_interval / math.ceil(scene.output_interval / dt)
    else:
        dt = float(scene.dt)
        if dt > dt_crit:
            warnings.warn(
                f"dt = {dt:.3e} s is above the critical estimate {dt_crit:.3e} s; the run may become unstable",
                stacklevel=2,
            )
    mats = scene.materials
    if dtype == jnp.float32:
        top = float(np.finfo(np.float32).max)
        for m in mats:
            for f in ("kn", "ks", "friction", "density", "rolling_resistance", "normal_damping", "shear_damping"):
                if abs(getattr(m, f)) > top:
                    raise SceneError(f"materials.{m.name}.{f}", f"{getattr(m, f):g} is beyond float32's range; use precision = \"float64\"")
    used = set(_used_materials(scene).tolist()) | set(materials_for_fill)
    physics = ContactPhysics(
        rolling=any(mats[k].rolling_resistance > 0 for k in used),
        normal_dashpot=any(mats[k].normal_damping > 0 for k in used),
        shear_dashpot=any(mats[k].shear_damping > 0 for k in used),
    )
    radius = scene.radius
    r_min, r_max = float(radius.min()), float(radius.max())
    skin = float(scene.skin) if scene.skin is not None else 0.5 * float(radius.mean())
    domain = _domain(scene)
    # A few much larger disks are searched apart, the cells sized by the rest.
    r_cells = nb.split_radius(radius)
    cell_size = 2 * (r_max if r_cells is None else r_cells) + skin
    # A cell holds at most what its area packs, and never more than every slot.
    cell_capacity = scene.cell_capacity or min(int(math.ceil(cell_size**2 / (math.pi * r_min**2))) + 2, n)
    grid = nb.Grid.covering(domain, cell_size, cell_capacity)
    large = None
    if r_cells is not None:
        large = nb.LargeDisks(slots=np.flatnonzero(radius > r_cells).astype(np.int32), radius=r_cells,
                              reach=int(math.ceil((2 * r_max + skin) / grid.cell_size)))
    k_start, kw_start = nb.starting_capacities(scene.position, radius, skin, scene.wall_start, scene.wall_end)
    k_cap = scene.neighbor_capacity or k_start
    walls = None
    if scene.n_walls:
        walls = Walls(
            start=jnp.asarray(scene.wall_start, dtype),
            end=jnp.asarray(scene.wall_end, dtype),
            velocity=jnp.asarray(scene.wall_velocity, dtype),
            material=jnp.asarray(scene.wall_material, jnp.int32),
            skip_start=jnp.asarray(scene.wall_skip_start, bool),
            **dict(zip(("previous", "following"),
                       (jnp.asarray(v) for v in wall_neighbours(scene.wall_start, scene.wall_end, scene.wall_skip_start)))),
            **_wall_motion(scene, dtype),
        )
    kw = scene.wall_capacity or kw_start
    particle_mats = set(np.unique(scene.material).tolist()) | set(materials_for_fill)
    limit = _displacement_limit(scene)
    model = Model(
        n=n,
        dt=dt,
        thickness=float(scene.thickness),
        dtype=dtype,
        n_materials=len(mats),
        uniform_material=next(iter(particle_mats)) if len(particle_mats) == 1 else None,
        physics=physics,
        local_damping=scene.local_damping > 0,
        grid=grid,
        skin=skin,
        neighbor_capacity=int(k_cap),
        wall_capacity=int(max(kw, 1)),
        walls=walls,
        max_wall_speed=_max_wall_speed(scene),
        sinks=tuple(tuple(float(v) for v in s) for s in scene.sinks),
        bond_pairs=(scene.bonds.i.astype(np.int32), scene.bonds.j.astype(np.int32)) if scene.bonds is not None and scene.bonds.count else None,
        domain=domain,
        compensated=dtype == jnp.float32,
        displacement_limit=limit,
        pair_chunks=PAIR_CHUNKS,
        pair_law=requested_pair_law(),
        large=large,
    )
    params = Params(
        materials=MaterialParams.from_materials(mats, dtype),
        gravity=jnp.asarray(scene.gravity, dtype),
        local_damping=jnp.asarray(scene.local_damping, dtype),
        bonds=_bond_params(scene, dtype),
        wall_remove_at=jnp.asarray(scene.wall_remove_at, dtype) if scene.n_walls else None,
    )
    state = initial_state(scene, model)
    return Simulation(model=model, params=params, state=state, dt_critical=dt_crit)


def _wall_motion(scene: Scene, dtype) -> dict:
    """The :class:`Walls` fields ``rotation`` and ``servo``, each only where
    the scene has rotating or servo walls."""
    m = scene.wall_motion
    out = {}
    if m is None:
        return out
    if m.rotates:
        out["rotation"] = Rotation(center=jnp.asarray(m.rotation_center, dtype),
                                   angular_velocity=jnp.asarray(m.angular_velocity, dtype))
    if m.servo_count:
        s = m.servo_count
        out["servo"] = Servo(
            group=jnp.asarray(np.where(m.servo_group >= 0, m.servo_group, s), jnp.int32),
            direction=jnp.asarray(m.servo_direction, dtype),
            force=jnp.asarray(m.servo_force, dtype),
            gain=jnp.asarray(m.servo_gain, dtype),
            max_speed=jnp.asarray(m.servo_max_speed, dtype),
        )
    return out


def _max_wall_speed(scene: Scene) -> float:
    """The fastest any wall point moves [m/s] (the lists' rebuild test, and
    whether a run may check energy): translation, rotation and servo caps."""
    if scene.wall_motion is None:
        return float(np.max(np.linalg.norm(scene.wall_velocity, axis=1), initial=0.0))
    speed = scene.wall_motion.max_speed(scene.wall_start, scene.wall_end, scene.wall_velocity)
    return float(np.max(speed, initial=0.0))


# With max_displacement = "auto", initial overlaps deeper than this fraction
# of the smaller radius turn on a cap of AUTO_DISPLACEMENT_LIMIT radii per step.
AUTO_OVERLAP_THRESHOLD = 0.1
AUTO_DISPLACEMENT_LIMIT = 0.1


def deepest_overlap(scene: Scene) -> float:
    """The deepest initial overlap (disk-disk and disk-wall) as a fraction of
    the smaller radius involved (host side, scipy)."""
    x = np.asarray(scene.position, float)
    r = np.asarray(scene.radius, float)
    deepest = 0.0
    i, j, gap = nb.close_pairs(x, r)
    if len(i):
        deepest = float(np.max(-gap / np.minimum(r[i], r[j])))
    if scene.n_walls and len(x):
        gap = segment_distances(x, scene.wall_start, scene.wall_end)
        deepest = max(deepest, float(np.max((r[:, None] - gap) / r[:, None])))
    return deepest


def _displacement_limit(scene: Scene) -> Optional[float]:
    """The model's displacement limit from ``scene.max_displacement``."""
    value = scene.max_displacement
    if value == "auto":
        depth = deepest_overlap(scene)
        if depth <= AUTO_OVERLAP_THRESHOLD:
            return None
        warnings.warn(
            f"the initial state has overlaps up to {depth:.2f} of a radius: each disk's translation is "
            f"capped at {AUTO_DISPLACEMENT_LIMIT:g} of its radius per step while the run lasts "
            "(simulation.max_displacement; 0 turns the cap off)", stacklevel=3)
        value = AUTO_DISPLACEMENT_LIMIT
    value = float(value)
    if value == 0:
        return None
    if not value > 0 or not math.isfinite(value):
        raise SceneError("simulation.max_displacement", f"must be \"auto\", 0 or a positive fraction of the radius, got {value!r}")
    return value


def _bond_params(scene: Scene, dtype):
    if scene.bonds is None or not scene.bonds.count:
        return None
    b = scene.bonds
    return BondParams(
        normal_stiffness=jnp.asarray(b.normal_stiffness, dtype),
        shear_stiffness=jnp.asarray(b.shear_stiffness, dtype),
        radius_multiplier=jnp.asarray(b.radius_multiplier, dtype),
        tensile_strength=jnp.asarray(b.tensile_strength, dtype),
        shear_strength=jnp.asarray(b.shear_strength, dtype),
    )


def _pad(a, n, fill):
    a = np.asarray(a)
    if a.shape[0] == n:
        return a
    pad = np.full((n - a.shape[0],) + a.shape[1:], fill, dtype=a.dtype)
    return np.concatenate([a, pad])


def initial_state(scene: Scene, model: Model) -> State:
    n, dtype = model.n, model.dtype
    n0 = scene.n_particles
    park = np.asarray(model.domain[:2])
    alive = np.zeros(n, bool)
    alive[:n0] = True
    bonds = None
    if model.bond_pairs is not None:
        bonds = init_bond_state(len(model.bond_pairs[0]), dtype)
    position = jnp.asarray(_pad(scene.position, n, 0.0) * alive[:, None] + (~alive)[:, None] * park, dtype)
    return State(
        position=position,
        velocity=jnp.asarray(_pad(scene.velocity, n, 0.0), dtype),
        angular_velocity=jnp.asarray(_pad(scene.angular_velocity, n, 0.0), dtype),
        radius=jnp.asarray(_pad(scene.radius, n, float(scene.radius.min())), dtype),
        material=jnp.asarray(_pad(scene.material, n, int(scene.material[0])), jnp.int32),
        fixed=jnp.asarray(_pad(scene.fixed, n, False), bool),
        alive=jnp.asarray(alive),
        removed_time=jnp.full((n,), jnp.nan, dtype),
        time=jnp.zeros((), dtype),
        step=jnp.zeros((), jnp.int32),
        contacts=_contact_list(n, model.neighbor_capacity, n, dtype),
        wall_contacts=(_contact_list(n, model.wall_capacity, model.walls.count, dtype, side=True)
                       if model.walls is not None else None),
        bonds=bonds,
        lists=ListKeeping(
            reference_position=position,
            reference_time=jnp.zeros((), dtype),
            rebuild=jnp.ones((), bool),
            overflow=jnp.zeros((), jnp.int32),
            rebuilds=jnp.zeros((), jnp.int32),
            needed=jnp.zeros((3,), jnp.int32),
        ),
        position_error=jnp.zeros_like(position) if model.compensated else None,
        time_error=jnp.zeros((), dtype) if model.compensated else None,
        limited=jnp.zeros((), jnp.int64) if model.displacement_limit is not None else None,
        servo=(initial_servo_state(model.walls.servo.count, dtype)
               if model.walls is not None and model.walls.servo is not None else None),
    )


def _contact_list(n, capacity, empty, dtype, side=False):
    return ContactList(
        jnp.full((capacity,), n, jnp.int32),
        jnp.full((capacity,), empty, jnp.int32),
        jnp.zeros((capacity,), dtype),
        jnp.zeros((capacity,), dtype),
        jnp.zeros((capacity,), dtype) if side else None,
    )

