#!/usr/bin/env python3
"""Where derivatives through a rollout agree with finite differences, per parameter and observable (issues 5, 11).

DEM flow is chaotic: a perturbation of a contact parameter grows by orders of
magnitude as it passes from contact to contact, so the derivative of a
rollout's outcome with respect to the parameter grows with the horizon and
stops predicting the outcome of any finite change. This script measures,
for each parameter that ``calibrate draw`` fits, over which horizon the
derivative through the rollout still agrees with finite differences, by the
criterion of ``calibration.draw_gradient`` (10 %, against the nearest of the
central and one-sided differences at h = 1e-6 p).

Scenes (float64 throughout; --float32 adds one float32 row):

* hopper: ``--disks`` disks (r = 4-5 mm, kn = ks = 1e7 N/m, friction 0.5,
  rolling resistance 0.5, Table 2's) settled in a V hopper on a trap door
  across its 4-diameter slot (local damping 0.7); then the door goes,
  damping is switched off, and they discharge into a sink 3 cm below the
  slot. Parameters: the ore's friction, rolling resistance and normal
  stiffness kn. Observables: the drawn mass ``sum_i m_i sigmoid((y_slot -
  y_i) / w)`` [kg per m of thickness] and the mean height of the disks [m].
* barrier: the reduced barrier of ``calibrate bond-modulus``
  (``calibration.barrier_scene``: Table 3's chain of 10 disks, clamped at
  both ends, bonds at E_bar = 5e7 Pa, the same viscous damping and loading
  time) carrying ``--fill-layers`` layers of Table 4's waste disks as DEM
  particles, resting on it between two side walls.
  Parameter: the bond modulus. Observables: the barrier's mean sag [m] and
  the fill's mean height [m]. Beside it, one row of the lumped-fill scene
  that ``calibrate bond-modulus`` fits (``calibration.barrier_model``).

Derivatives: forward mode (``jax.jvp``, one parameter per pass) of a rollout
observed at every step, so that one pass gives the derivative at every
horizon; reverse mode (``jax.jacrev``) would need one pass per horizon and
observable. One ``jacrev`` at one horizon checks the ``jvp`` and times it.
Differences: central at relative steps 1e-2, 1e-4, 1e-6, 1e-8 and one-sided
at 1e-6, one forward rollout per step and sign, observed at every step.

It writes ``docs/gradient_horizon.md`` (a summary table first) and
``docs/gradient_horizon.png``.

Usage::

    python benchmarks/gradient_horizon.py [--disks N] [--horizons 10 30 ...] [--fill-layers L] [--out docs]
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import math
import platform
import sys
import time
from pathlib import Path
from typing import Callable

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(HERE))  # benchmarks/machine.py

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxdraw.engine  # noqa: E402,F401  (x64)
from calibration import barrier_scene as bscene  # noqa: E402
from calibration import draw_gradient as criterion  # noqa: E402
from calibration.barrier_model import barrier_model  # noqa: E402
from jaxdraw.draw import paper, scenes  # noqa: E402
from jaxdraw.engine import bonds as jbonds  # noqa: E402
from jaxdraw.engine import simulate  # noqa: E402
from jaxdraw.engine.materials import Material  # noqa: E402
from jaxdraw.engine.packing import random_disks  # noqa: E402
from jaxdraw.engine.scene import BondSpec, make_scene  # noqa: E402
from jaxdraw.engine.viscous import viscously_damped  # noqa: E402

import machine as host  # noqa: E402  (benchmarks/machine.py)

HORIZONS = (10, 30, 100, 200, 300, 500, 700, 1000, 2000, 3000, 5000, 10000)
STEPS = (1e-2, 1e-4, 1e-6, 1e-8)
LOCAL = criterion.FD_STEP  # the differences the criterion compares with
R_MAX, R_MIN = 0.005, 0.004
HALF_SLOT = 0.02  # 4 diameters wide
SETTLE_STEPS = 50000
Y_SLOT = -0.01  # the drawn mass counts disks whose centres are this far below the slot [m]
SINK_TOP = -0.03  # drawn disks leave the run here, frozen where they entered (counted as drawn)
WIDTH = 0.0025  # of the sigmoid [m]
ORE_ROLLING = paper.TABLE_2.rolling_resistance  # 0.5
AGREE_FINITE = 0.25  # AD against the 1 % secant: the derivative predicts a 1 % change
JACREV_HORIZON = 300  # the horizon of the reverse-mode check
FLOAT32_STEP = 1e-3  # relative step of the float32 row's differences (1e-6 is below its round-off)
BOND_MODULUS = bscene.PAPER_BOND_MODULUS  # E_bar [Pa] of the barrier measurement
FILL_GAP = 1e-5  # [m] the fill starts this far above the barrier (resting on it, as the lumped fill)
# Calibration names of the parameters measured here.
CALIBRATION_NAMES = {"friction": "ore.friction", "rolling_resistance": "ore.rolling_resistance",
                     "bond_modulus": "bond_modulus"}


@dataclasses.dataclass
class Case:
    """One scene's measurement: what runs, what is varied, what is observed.

    run(params) -> (obs [n, k], positions [n, N, 2]) is jitted over n steps;
    setters[name](params, value) -> params; values[name]: the value at which
    derivatives are taken.
    """

    label: str
    description: str
    dt: float
    n_steps: int
    observables: tuple
    values: dict
    setters: dict
    run: Callable
    params: object
    observe: Callable = None  # (params, state) -> [k], for the reverse-mode check
    step: Callable = None
    state: object = None


# --- the hopper ---------------------------------------------------------------


def hopper(n_disks: int, seed: int = 0, precision: str = "float64"):
    """The scene and the id of the ore material."""
    ore = Material(name="ore", kn=1e7, ks=1e7, friction=0.5, density=2500.0, rolling_resistance=ORE_ROLLING)
    # Contacts take the smaller friction and rolling resistance: the ore's.
    wall = Material(name="wall", kn=1e7, ks=1e7, friction=1.0, rolling_resistance=1.0)
    rng = np.random.default_rng(seed)
    # Fill the V (walls x = +-(HALF_SLOT + 0.8 y)) in three widening layers.
    pos, rad = np.zeros((0, 2)), np.zeros(0)
    layers = [(0.02, 0.0, 0.03), (0.04, 0.03, 0.06), (0.065, 0.06, 0.25)]
    per_layer = [n_disks // 6, n_disks // 4, n_disks - n_disks // 6 - n_disks // 4]
    for (half, y0, y1), count in zip(layers, per_layer):
        p, r = random_disks(rng, count, R_MIN, R_MAX, (-half, y0, half, y1), pos, rad)
        pos, rad = np.concatenate([pos, p]), np.concatenate([rad, r])
    walls = [
        {"points": [[-0.2, 0.3], [-0.2, 0.225], [-HALF_SLOT, 0.0]], "material": "wall"},
        {"points": [[HALF_SLOT, 0.0], [0.2, 0.225], [0.2, 0.3]], "material": "wall"},
        {"points": [[-HALF_SLOT, 0.0], [HALF_SLOT, 0.0]], "material": "wall"},  # the trap door, last
    ]
    # A sink 3 cm below the slot takes the drawn disks (a floor would be hit at
    # over 1 m/s, faster than contacts this soft can stop within a radius).
    scene = make_scene([ore, wall], {"position": pos, "radius": rad, "material": "ore"}, walls,
                       sinks=((-0.4, -0.3, 0.4, SINK_TOP),),
                       gravity=(0.0, -9.81), duration=1.0, precision=precision, local_damping=0.7,
                       domain=(-0.4, -0.3, 0.4, 0.4),
                       # Raw rollouts cannot grow a buffer: give every list room for a dense pack.
                       neighbor_capacity=4 * n_disks, wall_capacity=2 * n_disks, cell_capacity=12)
    return scene, 0


def settled(scene, steps):
    """Model, the discharge's parameters (door open, no damping) and the state after settling."""
    sim = simulate.build(scene)
    step = simulate.make_step(sim.model)
    state, _ = jax.jit(lambda p, s: simulate.rollout(step, p, s, steps))(sim.params, sim.state)
    assert int(state.overflow) == 0, "a list overflowed while settling"
    return sim.model, opened(sim.params, state.time), state


def opened(params, time):
    """The discharge's parameters: the door (the last wall) goes at ``time``, no damping."""
    return params.replace(local_damping=jnp.zeros_like(params.local_damping),
                          wall_remove_at=params.wall_remove_at.at[-1].set(time))


def hopper_observe(model):
    def observe(params, state):
        mass, _ = simulate.mass_and_inertia(model, params, state)
        y = state.position[:, 1]
        drawn = jnp.sum(mass * jax.nn.sigmoid((Y_SLOT - y) / WIDTH))
        return jnp.stack([drawn, jnp.mean(y)])

    return observe


def material_setter(name, ore):
    def set_value(params, value):
        materials = params.materials
        return params.replace(materials=materials.replace(
            **{name: getattr(materials, name).at[ore].set(value)}))

    return set_value


def scan_case(label, description, model, step, params, state, observe, n_steps, observables, values, setters):
    @jax.jit
    def run(p):
        final, (obs, pos) = simulate.rollout(step, p, state, n_steps, observe=lambda s: (observe(p, s), s.position))
        return obs, pos, final.overflow

    return Case(label=label, description=description, dt=float(model.dt), n_steps=n_steps,
                observables=observables, values=values, setters=setters, run=run, params=params,
                observe=observe, step=step, state=state)


def hopper_case(n_disks, n_steps, log=print):
    scene, ore = hopper(n_disks)
    t0 = time.perf_counter()
    model, params, state = settled(scene, SETTLE_STEPS)
    energy = float(simulate.kinetic_energy(model, params, state))
    weight = float(jnp.sum(simulate.mass_and_inertia(model, params, state)[0]) * 9.81 * 2 * R_MAX)
    log(f"hopper settled in {SETTLE_STEPS} steps ({time.perf_counter() - t0:.1f} s): kinetic energy "
        f"{energy / weight:.1e} of the disks' weight times a diameter")
    names = ("friction", "rolling_resistance", "kn")
    values = {n: float(getattr(params.materials, n)[ore]) for n in names}
    description = (
        f"{scene.n_particles} disks (r = {R_MIN * 1e3:g}-{R_MAX * 1e3:g} mm, kn = ks = 1e7 N/m, friction 0.5, "
        f"rolling resistance {ORE_ROLLING:g} (Table 2's), 2500 kg/m^3; the walls' friction and rolling "
        f"resistance are higher, so contacts take the ore's) settled for {SETTLE_STEPS} steps (local damping "
        f"0.7, kinetic energy left {energy / weight:.0e} of m g d) on a trap door across the "
        f"{2 * HALF_SLOT * 100:g} cm (4 diameters) slot of a V hopper; at H = 0 the door goes and damping is "
        f"switched off, and the disks discharge into a sink {-SINK_TOP * 100:g} cm below the slot; automatic "
        f"step dt = {model.dt:.3e} s. Observables after H steps: the drawn mass, sum_i m_i sigmoid((y_slot - "
        f"y_i) / w) (y_slot = {Y_SLOT * 100:g} cm, w = {WIDTH * 1e3:g} mm) [kg per m of thickness], and the "
        "mean height of the disks [m]. Parameters p: the ore's friction, rolling resistance and normal "
        "stiffness kn (not fitted by `calibrate draw`; kept as the stiffness's reference).")
    case = scan_case("hopper", description, model, simulate.make_step(model), params, state,
                     hopper_observe(model), n_steps, ("drawn mass", "mean height"), values,
                     {n: material_setter(n, ore) for n in names})
    case.scene = scene
    return case


def hopper_float32(case64, n_disks):
    """The same hopper settled and discharged in float32 (its compensated positions), for one row."""
    scene, ore = hopper(n_disks, precision="float32")
    model, params, state = settled(scene, SETTLE_STEPS)
    return scan_case("hopper float32", "", model, simulate.make_step(model), params, state,
                     hopper_observe(model), case64.n_steps, case64.observables,
                     {"friction": case64.values["friction"]}, {"friction": material_setter("friction", ore)})


# --- the barrier under a fill of waste disks --------------------------------


def loaded_barrier(fill_layers: int, seed: int = 0):
    """The reduced barrier of `calibration.barrier_scene` with its fill as DEM disks.

    Returns (scene, indices of the free barrier disks, indices of the waste disks).
    """
    R, rw = bscene.BARRIER_RADIUS, bscene.WASTE_RADIUS
    config = bscene.BarrierConfig()
    n = config.span_disks + 2
    x = np.arange(n) * (2 * R + bscene.GAP)
    x = x - x.mean()
    fixed = np.zeros(n, bool)
    fixed[[0, -1]] = True
    inner = x[-1] + R  # the side walls stand at +-inner
    rng = np.random.default_rng(seed)
    pitch = 2.1 * rw
    fill = []
    for layer in range(fill_layers):
        shift = 0.5 * pitch * (layer % 2)
        xs = np.arange(-inner + rw + 0.01 * rw + shift, inner - rw, pitch)
        ys = np.full(xs.shape, R + rw + FILL_GAP + layer * pitch)
        xs = xs + rng.uniform(-0.03, 0.03, xs.shape) * rw  # breaks the lattice's symmetry
        fill.append(np.stack([xs, ys], axis=1))
    fill = np.concatenate(fill)
    barrier = Material(name="barrier", kn=bscene.BARRIER_CONTACT_STIFFNESS, ks=paper.TABLE_3.shear_stiffness,
                       friction=bscene.BARRIER_FRICTION, density=bscene.BARRIER_DENSITY)
    waste = paper.TABLE_4.material("waste")
    wall = paper.TABLE_1_WALL.material("wall")
    i = np.arange(n - 1)
    kn, ks = (np.asarray(k) for k in jbonds.bond_stiffness_from_modulus(
        BOND_MODULUS, config.stiffness_ratio, np.full(n - 1, R), np.full(n - 1, R)))
    bonds = BondSpec(i=i, j=i + 1, normal_stiffness=kn, shear_stiffness=ks, radius_multiplier=np.ones(n - 1),
                     tensile_strength=np.full(n - 1, np.inf), shear_strength=np.full(n - 1, np.inf))
    top = fill[:, 1].max() + 4 * rw
    m = len(fill)
    walls = [{"points": [[-inner, top], [-inner, -4 * R]], "material": "wall"},
             {"points": [[inner, -4 * R], [inner, top]], "material": "wall"}]
    scene = make_scene(
        [barrier, waste, wall],
        {"position": np.concatenate([np.stack([x, np.zeros(n)], axis=1), fill]),
         "radius": np.concatenate([np.full(n, R), np.full(m, rw)]),
         "material": ["barrier"] * n + ["waste"] * m, "fixed": np.concatenate([fixed, np.zeros(m, bool)])},
        walls, bonds=bonds, gravity=(0.0, -bscene.GRAVITY), local_damping=0.0, duration=1.0,
        precision="float64", domain=(-inner - 4 * R, -10 * R, inner + 4 * R, top + 4 * R),
        neighbor_capacity=8 * (n + m), wall_capacity=2 * (n + m), cell_capacity=12)
    return scene, np.flatnonzero(~fixed), np.arange(n, n + m)


def barrier_case(fill_layers, log=print):
    scene, free, waste = loaded_barrier(fill_layers)
    config = bscene.BarrierConfig()
    sim = simulate.build(scene)
    model = sim.model
    dt = float(model.dt)
    # calibrate bond-modulus's damping and loading time (calibration.barrier_model).
    omega = bscene.first_mode_frequency(config, config.settled_modulus, model.thickness)
    n_steps = int(math.ceil(config.settle / omega / dt))
    step = viscously_damped(simulate.make_step(model), 2.0 * omega, dt)
    radius = sim.state.radius
    bi, bj = jnp.asarray(scene.bonds.i), jnp.asarray(scene.bonds.j)
    y0 = jnp.asarray(scene.position[free, 1])

    def set_modulus(params, value):
        kn, ks = jbonds.bond_stiffness_from_modulus(value, config.stiffness_ratio, radius[bi], radius[bj])
        return params.replace(bonds=dataclasses.replace(params.bonds, normal_stiffness=kn, shear_stiffness=ks))

    def observe(params, state):
        return jnp.stack([jnp.mean(state.position[free, 1] - y0), jnp.mean(state.position[waste, 1])])

    log(f"barrier: {scene.n_particles} disks, dt = {dt:.3e} s, {n_steps} steps of loading")
    description = (
        f"the reduced barrier of `calibrate bond-modulus` ({config.span_disks} free disks of Table 3, "
        f"R = {bscene.BARRIER_RADIUS * 100:g} cm, clamped at two fixed end disks, parallel bonds at E_bar = "
        f"{BOND_MODULUS:.0e} Pa, kappa = {config.stiffness_ratio:g}) carrying {len(waste)} waste disks of "
        f"Table 4 (r = {bscene.WASTE_RADIUS * 1e3:g} mm, {fill_layers} jittered layers) as DEM particles, "
        f"placed at rest {FILL_GAP * 1e3:g} mm above it between two side walls (Table 1's), gravity from "
        f"t = 0; the same mass-proportional viscous damping (c = 2 omega_1 = {2 * omega:.1f} 1/s) and loading "
        f"time ({n_steps} steps, {n_steps * dt * 1e3:.0f} ms) as calibrate bond-modulus; dt = {dt:.3e} s. "
        "Observables: the mean sag of the free barrier disks [m] (negative downwards) and the mean height "
        "of the waste disks [m]. Parameter: the bond modulus E_bar.")
    return scan_case("barrier", description, model, step, set_modulus(sim.params, BOND_MODULUS), sim.state,
                     observe, n_steps, ("sag", "fill height"), {"bond_modulus": BOND_MODULUS},
                     {"bond_modulus": set_modulus})


# --- the measurement ------------------------------------------------------------


def _timed_compiled(fn, *args):
    """(output, compile seconds, run seconds) of jit(fn)(*args)."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    t1 = time.perf_counter()
    out = jax.block_until_ready(compiled(*args))
    return out, t1 - t0, time.perf_counter() - t1


def measure(case, steps=STEPS, local=LOCAL, reverse_check=False, log=print):
    """Differences at `steps`, one-sided at `local`, forward mode, per parameter of `case`."""
    t0 = time.perf_counter()

    def forward(p):
        obs, pos, overflow = case.run(p)
        assert int(overflow) == 0, f"{case.label}: a list overflowed"
        return np.asarray(obs), np.asarray(pos)

    base, _ = forward(case.params)
    tf = time.perf_counter()
    forward(case.params)
    res = dict(case=case, base=base, fd={}, one_sided={}, separation={}, ad={}, timing={}, steps=steps,
               local=local, forward_seconds=time.perf_counter() - tf)
    dtype = case.state.position.dtype
    for name, value in case.values.items():
        set_value = case.setters[name]
        for h_rel in steps:
            h = h_rel * value
            plus, pos_plus = forward(set_value(case.params, value + h))
            minus, pos_minus = forward(set_value(case.params, value - h))
            res["fd"][name, h_rel] = (plus - minus) / (2 * h)
            if h_rel == local:
                res["one_sided"][name] = ((plus - base) / h, (base - minus) / h)
                res["separation"][name] = np.max(np.linalg.norm(pos_plus - pos_minus, axis=-1), axis=1)

        def tangent(v, set_value=set_value):
            return jax.jvp(lambda u: case.run(set_value(case.params, u))[0], (v,), (jnp.ones_like(v),))[1]

        ad, compile_s, run_s = _timed_compiled(tangent, jnp.asarray(value, dtype))
        res["ad"][name] = np.asarray(ad)
        res["timing"][name] = (compile_s, run_s)
        log(f"{case.label}, {name}: differences and forward mode done at {time.perf_counter() - t0:.0f} s "
            f"(jvp over {case.n_steps} steps: {run_s:.1f} s, compile {compile_s:.1f} s)")
    if reverse_check:
        res["reverse"] = reverse_mode(case, JACREV_HORIZON, log)
    res["seconds"] = time.perf_counter() - t0
    return res


def reverse_mode(case, H, log=print):
    """jacrev of the observables after H steps w.r.t. every parameter at once: ([k, P], compile s, run s)."""
    names = tuple(case.values)
    every = 100 if H % 100 == 0 else None

    def outcome(v):
        p = case.params
        for i, name in enumerate(names):
            p = case.setters[name](p, v[i])
        final, _ = simulate.rollout(case.step, p, case.state, H, checkpoint_every=every)
        return case.observe(p, final)

    v = jnp.asarray([case.values[n] for n in names], case.state.position.dtype)
    jac, compile_s, run_s = _timed_compiled(jax.jacrev(outcome), v)
    log(f"{case.label}: reverse mode at H = {H}: {run_s:.1f} s, compile {compile_s:.1f} s")
    return dict(H=H, jac=np.asarray(jac), names=names, compile=compile_s, run=run_s)


def local_of(res, name, k):
    """[n] the criterion's disagreement of forward mode with the `local` differences."""
    forward, backward = (a[:, k] for a in res["one_sided"][name])
    return criterion.local_disagreement(res["ad"][name][:, k], res["fd"][name, res["local"]][:, k],
                                        forward, backward)


def kinked(res, name, H, k):
    forward, backward = (a[H - 1, k] for a in res["one_sided"][name])
    return float(criterion.disagreement(forward, backward)) > criterion.AGREE


def horizons_of(res):
    """{(name, observable): (informative H by the criterion, H within AGREE_FINITE of the 1 % secant)}."""
    out = {}
    case = res["case"]
    for name in case.values:
        for k, obs in enumerate(case.observables):
            secant = criterion.disagreement(res["ad"][name][:, k], res["fd"][name, res["steps"][0]][:, k])
            out[name, obs] = (criterion.informative_horizon(local_of(res, name, k)),
                              criterion.informative_horizon(secant, AGREE_FINITE))
    return out


def lumped_barrier(log=print):
    """calibrate bond-modulus's own scene: forward mode of the mean sag against differences, whole loading."""
    model = barrier_model(bscene.BarrierConfig())
    E, h = BOND_MODULUS, LOCAL
    t0 = time.perf_counter()
    response, tangent = model.derivative(E)  # d / d ln E
    sag = [float(np.mean(model.simulate(E * (1 + s * h)).sag)) for s in (1, -1)]
    base = float(np.mean(response.sag))
    ad = float(np.mean(tangent.sag)) / E
    central, forward, backward = ((sag[0] - sag[1]) / (2 * h * E), (sag[0] - base) / (h * E),
                                  (base - sag[1]) / (h * E))
    local = float(criterion.local_disagreement(ad, central, forward, backward))
    log(f"lumped barrier: {model.n_steps} steps, disagreement {local:.1e} ({time.perf_counter() - t0:.0f} s)")
    return dict(steps=model.n_steps, dt=model.dt, ad=ad, central=central, disagreement=local,
                n_disks=model.scene.n_particles, sag=base)


def quick_dt():
    """The quick scene's time step [s], as its draw takes it (jaxdraw.draw.run.build_simulation)."""
    from jaxdraw.draw.run import build_simulation

    return float(build_simulation(scenes.build_scene(scenes.quick_setup())).model.dt)


# --- the report -------------------------------------------------------------------


def machine():
    cpu = host.cpu_model() or platform.processor() or platform.machine()
    load = host.load_average()
    return (f"{cpu}, {host.cpu_count()} cores (shared with other jobs; load average "
            f"{load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} (1, 5, 15 min) at the end), "
            f"Python {platform.python_version()}, jax {jax.__version__}, {platform.system()} {platform.release()}")


def plot(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [(res, name) for res in results for name in res["case"].values]
    fig, axes = plt.subplots(len(rows), 3, figsize=(15, 3.6 * len(rows)), constrained_layout=True, squeeze=False)
    colors = dict(zip(STEPS, ("tab:red", "tab:orange", "tab:green", "tab:purple")))
    for row, (res, name) in enumerate(rows):
        case = res["case"]
        steps = np.arange(1, case.n_steps + 1)
        for k, obs in enumerate(case.observables):
            ax = axes[row, k]
            for h_rel in res["steps"]:
                ax.loglog(steps, np.abs(res["fd"][name, h_rel][:, k]), color=colors[h_rel], lw=0.8, alpha=0.7,
                          label=f"|central difference|, h = {h_rel:g} p")
            ax.loglog(steps, np.abs(res["ad"][name][:, k]), "k-", lw=1.2, label="|forward mode|")
            ax.set_title(f"{case.label}: d({obs}) / d({name})")
            ax.set_xlabel("horizon H [steps]")
            ax.grid(True, which="both", alpha=0.3)
            if k == 0:
                ax.legend(fontsize=7)
        ax = axes[row, 2]
        for k, (obs, ls) in enumerate(zip(case.observables, ("-", "--"))):
            ax.loglog(steps, np.maximum(local_of(res, name, k), 1e-16), ls=ls, color="k", lw=0.9,
                      label=f"{obs}: criterion (nearest h = {res['local']:g} difference)")
            secant = criterion.disagreement(res["ad"][name][:, k], res["fd"][name, res["steps"][0]][:, k])
            ax.loglog(steps, np.maximum(secant, 1e-16), ls=ls, color="tab:red", lw=0.7,
                      label=f"{obs}: against the {res['steps'][0]:g} secant")
        ax.axhline(criterion.AGREE, color="k", lw=0.6, ls=":")
        ax.set_title(f"{case.label}: |AD - FD| / max(|AD|, |FD|), wrt {name}")
        ax.set_xlabel("horizon H [steps]")
        ax.set_ylim(1e-10, 3)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6)
    fig.suptitle("Forward-mode derivative against finite differences over the rollout horizon, float64")
    fig.savefig(path, dpi=90)
    plt.close(fig)


def summary(results, f32, lumped, qdt, first):
    """The summary table's rows, and the HORIZONS the calibration quotes."""
    lines = ["| parameter | observable | scene | informative horizon [steps] | [ms] | in quick-scene steps | "
             f"share of the first observable ({first:g} s) | verdict |",
             "|---|---|---|---:|---:|---:|---:|---|"]
    table = {}
    for res in results:
        case = res["case"]
        for (name, obs), (H, _) in horizons_of(res).items():
            ms = H * case.dt * 1e3
            fitted = CALIBRATION_NAMES.get(name)
            if fitted is None:
                verdict = "not fitted by `calibrate draw` (reference)"
            elif name == "bond_modulus":
                verdict = ("not usable in `calibrate draw`; AD is used by `calibrate bond-modulus` on its "
                           "reduced barrier with a lumped fill (row below)")
            else:
                verdict = "not usable in `calibrate draw`"
            lines.append(f"| {fitted or name} | {obs} | {case.label} | {H} | {ms:.1f} | {ms * 1e-3 / qdt:.0f} | "
                         f"{ms * 1e-3 / first:.2%} | {verdict} |")
            if fitted:
                previous = table.get(fitted)
                section = f"Summary; {case.label}: d({obs}) / d({name})"
                if previous is None or H < previous[0]:
                    table[fitted] = (H, ms, case.label, section)
                table.setdefault(("observables", fitted), []).append(obs)
    agree = lumped["disagreement"] < criterion.AGREE
    lumped_ms = lumped["steps"] * lumped["dt"] * 1e3
    lines.append(f"| bond_modulus | sag | lumped barrier (`calibrate bond-modulus`, {lumped['n_disks']} disks, "
                 f"no contacts) | {'>= ' if agree else 'not '}{lumped['steps']} (the whole loading) | "
                 f"{lumped_ms:.1f} | {lumped_ms * 1e-3 / qdt:.0f} | {lumped_ms * 1e-3 / first:.2%} | "
                 f"{'usable: `calibrate bond-modulus` fits E_bar by forward mode' if agree else 'not usable'} "
                 f"(disagreement {lumped['disagreement']:.0e} at the end of loading) |")
    if f32 is not None:
        (H, _), = [v for (n, o), v in horizons_of(f32).items() if o == "drawn mass"]
        ms = H * f32["case"].dt * 1e3
        lines.append(f"| ore.friction | drawn mass | hopper, float32 (differences at h = {f32['local']:g}) | {H} | "
                     f"{ms:.1f} | {ms * 1e-3 / qdt:.0f} | {ms * 1e-3 / first:.2%} | round-off's horizon |")
    return lines, table


def case_sections(res):
    case = res["case"]
    dt, steps, local = case.dt, res["steps"], res["local"]
    shown = [H for H in HORIZONS if H <= case.n_steps] + ([case.n_steps] if case.n_steps not in HORIZONS else [])
    lines = [f"## {case.label.capitalize()}", "", f"Scene: {case.description}", ""]
    for name in case.values:
        c, r = res["timing"][name]
        lines.append(f"- Forward mode wrt {name}: {r:.1f} s for all {case.n_steps} horizons at once (compile "
                     f"{c:.1f} s); a plain rollout of {case.n_steps} steps takes {res['forward_seconds']:.1f} s.")
    rev = res.get("reverse")
    if rev:
        H = rev["H"]
        worst = max(float(criterion.disagreement(rev["jac"][k, i], res["ad"][n][H - 1, k]))
                    for i, n in enumerate(rev["names"]) for k in range(len(case.observables)))
        lines.append(f"- Reverse mode (`jax.jacrev`, checkpointed every 100 steps) at the one horizon H = {H}, all "
                     f"{len(rev['names'])} parameters: {rev['run']:.1f} s (compile {rev['compile']:.1f} s); it "
                     f"equals forward mode there to {worst:.0e} relative. Reverse mode gives every parameter at "
                     "one horizon per observable; forward mode every horizon per parameter. The study needs "
                     "every horizon, so forward mode is the cheaper one here (and for a calibration of 2-3 "
                     "parameters against tens of observables it would be too).")
    lines.append("")
    for name in case.values:
        for k, obs in enumerate(case.observables):
            disagree = local_of(res, name, k)
            lines += [f"### {case.label}: d({obs}) / d({name})", "",
                      "| H [steps] | t [ms] | " + obs + " | forward mode | " +
                      " | ".join(f"FD h = {h:g}" for h in steps) + " | " +
                      " | ".join(f"disagr. {h:g}" for h in steps) + f" | one-sided {local:g}: +, - | criterion |",
                      "|---:|---:|---:|---:|" + "---:|" * (2 * len(steps) + 2)]
            for H in shown:
                g = res["ad"][name][H - 1, k]
                fds = [res["fd"][name, h][H - 1, k] for h in steps]
                forward, backward = (a[H - 1, k] for a in res["one_sided"][name])
                lines.append(f"| {H} | {H * dt * 1e3:.1f} | {res['base'][H - 1, k]:.4g} | {g:.3e} | "
                             + " | ".join(f"{v:.3e}" for v in fds) + " | "
                             + " | ".join(f"{float(criterion.disagreement(g, v)):.1e}" for v in fds)
                             + f" | {forward:.3e}, {backward:.3e}{' (differ)' if kinked(res, name, H, k) else ''}"
                             + f" | {disagree[H - 1]:.1e} |")
            lines.append("")
    sep = res["separation"]
    lines += [f"### {case.label}: divergence of trajectories", "",
              f"Largest distance between the same disk in the runs at p(1 + {local:g}) and p(1 - {local:g}):", "",
              "| H [steps] | " + " | ".join(f"{name} [m]" for name in case.values) + " |",
              "|---:|" + "---:|" * len(case.values)]
    for H in shown:
        lines.append(f"| {H} | " + " | ".join(f"{sep[name][H - 1]:.2e}" for name in case.values) + " |")
    lines += ["", f"### {case.label}: growth", ""]
    late = np.arange(1000, case.n_steps + 1)
    for name in case.values:
        for k, obs in enumerate(case.observables):
            if len(late) >= 100:
                rate = np.polyfit(late, np.log(np.abs(res["ad"][name][late - 1, k]) + 1e-300), 1)[0]
                lines.append(f"- |d({obs}) / d({name})| from forward mode grows by a factor e every "
                             f"{1 / rate:.0f} steps ({1e3 / rate * dt:.1f} ms) for H >= 1000.")
    early = np.arange(100, min(1000, case.n_steps) + 1)
    for name in case.values:
        rate = np.polyfit(early, np.log(sep[name][early - 1] + 1e-300), 1)[0]
        lines.append(f"- The separation of the p(1 +- {local:g}) trajectories ({name}) grows by a factor e every "
                     f"{1 / rate:.0f} steps ({1e3 / rate * dt:.1f} ms) between H = 100 and {early[-1]}.")
    lines += ["", f"### {case.label}: up to which horizon the derivative is informative", ""]
    for (name, obs), (H, finite) in horizons_of(res).items():
        lines.append(f"- d({obs}) / d({name}): forward mode agrees with the nearest h = {local:g} difference "
                     f"(central or one-sided, to {criterion.AGREE:.0%}, over the last tenth of the horizon) up to "
                     f"H = {H} ({H * dt * 1e3:.1f} ms); it predicts the effect of a {steps[0]:.0%} change (within "
                     f"{AGREE_FINITE:.0%} of the {steps[0]:g} secant, same window) up to H = {finite} "
                     f"({finite * dt * 1e3:.1f} ms).")
    kinks = [f"d({obs}) / d({name})" for name in case.values for k, obs in enumerate(case.observables)
             if kinked(res, name, shown[0], k)]
    if kinks:
        lines += ["", f"At H = {shown[0]} the one-sided differences of {', '.join(kinks)} already differ: the "
                  "packing sits on a kink of the contact law (contacts that came to rest on the Coulomb or "
                  "rolling limit, where a larger coefficient leaves them stuck and a smaller one lets them "
                  "slide), so there the derivative is one-sided and AD returns one branch (jnp.clip passes half "
                  "of the derivative to each side at an exact tie); the criterion takes the nearest difference."]
    lines.append("")
    return lines


def write_report(results, f32, lumped, qdt, path, png_name, argv, seconds):
    first = scenes.quick_setup().draw_interval
    rows, table = summary(results, f32, lumped, qdt, first)
    horizons = {k: v for k, v in table.items() if isinstance(k, str)}
    stated = {name: (h.steps, round(h.ms, 1)) for name, h in criterion.HORIZONS.items()}
    measured = {name: (H, round(ms, 1)) for name, (H, ms, _, _) in horizons.items()}
    worst = max(horizons.values(), key=lambda v: v[1])
    lines = [
        "# Derivatives through the rollout against finite differences, per parameter and observable",
        "",
        f"Written by `benchmarks/gradient_horizon.py` ({' '.join(argv) or 'defaults'}) on "
        f"{_dt.datetime.now().strftime('%Y-%m-%d %H:%M')}; machine: {machine()}. float64 unless marked; "
        f"the whole measurement took {seconds:.0f} s.",
        "",
        "## Summary",
        "",
        "The criterion (`calibration.draw_gradient`, one place): forward mode (`jax.jvp`) and a finite "
        f"difference at h = {LOCAL:g} p (above float64's round-off) agree at H where |g_AD - g_FD| / "
        f"max(|g_AD|, |g_FD|) < {criterion.AGREE:.0%} against the nearest of the central and the two one-sided "
        "differences (the one-sided ones where the rollout sits on a kink); the informative horizon is the "
        "longest H at which they agree at every step of its last tenth. The quick scene's step is "
        f"{qdt:.3e} s (0.8 of its critical estimate, as its draw takes it); its first observable (the column "
        f"and the barrier after the first draw) comes one draw, {first:g} s, after the opening.",
        "",
        *rows,
        "",
        f"**In plain words:** no derivative through the rollout of a draw is informative for `calibrate draw`. "
        f"The longest horizon over which forward mode agrees with finite differences for a parameter it fits is "
        f"{worst[0]} steps ({worst[1]:.1f} ms, {worst[1] * 1e-3 / first:.1%} of the first draw); past it the "
        "derivative grows exponentially as the disks' trajectories diverge while differences over finite "
        "steps stay bounded and change sign. The draw's own damping (local damping 0.7 during draws) would "
        "only shorten it (calibration/barrier_model.py: its sign(v) switching makes tangents grow without "
        "bound). Where the rollout has no contacts, the derivative is exact over the whole run: "
        "`calibrate bond-modulus` fits the bond modulus by forward mode on its reduced barrier, whose fill is "
        "a lumped load. `calibration.draw_gradient.refusal` quotes these numbers when `--method gradient` is "
        "asked for.",
        "",
        "`calibration/draw_gradient.py`'s `HORIZONS` (the shortest over each parameter's observables) copy this "
        f"table: {measured}" + ("." if stated == measured else f"; the module still holds {stated}: copy these."),
        "",
        f"![derivative against horizon]({png_name})",
        "",
    ]
    for res in results:
        lines += case_sections(res)
    if f32 is not None:
        H, _ = horizons_of(f32)["friction", "drawn mass"]
        lines += ["## Float32", "",
                  f"The same hopper settled and discharged in float32, forward mode wrt friction against "
                  f"central and one-sided differences at h = {f32['local']:g} (h = 1e-6 is below float32's "
                  f"round-off): d(drawn mass) / d(friction) is informative up to H = {H} "
                  f"({H * f32['case'].dt * 1e3:.1f} ms), against "
                  f"{horizons_of(results[0])['friction', 'drawn mass'][0]} in float64. Drawn mass at the last "
                  f"horizon: {float(np.ravel(f32['base'][-1])[0]):.4g} (float32) against "
                  f"{float(np.ravel(results[0]['base'][-1])[0]):.4g} (float64) kg/m; where the float32 pack did "
                  "not discharge, its horizon measures a jammed pack, not round-off.", ""]
    lines += ["## The lumped barrier of `calibrate bond-modulus`", "",
              f"{lumped['n_disks']} disks, {lumped['steps']} steps of {lumped['dt']:.3e} s, no contacts "
              f"(`calibration.barrier_model`): at E_bar = {BOND_MODULUS:.0e} Pa the mean sag is "
              f"{lumped['sag'] * 1e3:.3f} mm, d(sag)/dE_bar by forward mode {lumped['ad']:.6e} m/Pa, the central "
              f"difference at h = {LOCAL:g} {lumped['central']:.6e} m/Pa (criterion's disagreement "
              f"{lumped['disagreement']:.1e}).", ""]
    Path(path).write_text("\n".join(lines))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--disks", type=int, default=50)
    parser.add_argument("--horizon", type=int, default=max(HORIZONS), help="the hopper's longest horizon [steps]")
    parser.add_argument("--fill-layers", type=int, default=3)
    parser.add_argument("--float32", action="store_true",
                        help="add a float32 row (the hopper settled in float32; its drawn mass is shown beside the "
                             "float64 one, since a float32 pack that jams over the slot gives no horizon)")
    parser.add_argument("--out", type=Path, default=REPO / "docs")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    qdt = quick_dt()
    print(f"quick scene: dt = {qdt:.3e} s")
    hop = hopper_case(args.disks, args.horizon)
    results = [measure(hop, reverse_check=True)]
    f32 = None if not args.float32 else measure(hopper_float32(hop, args.disks), steps=(1e-2, FLOAT32_STEP),
                                               local=FLOAT32_STEP)
    results.append(measure(barrier_case(args.fill_layers)))
    lumped = lumped_barrier()
    args.out.mkdir(parents=True, exist_ok=True)
    png = args.out / "gradient_horizon.png"
    plot(results, png)
    write_report(results, f32, lumped, qdt, args.out / "gradient_horizon.md", png.name,
                 sys.argv[1:] if argv is None else argv, time.perf_counter() - t0)
    print(f"wrote {args.out / 'gradient_horizon.md'} and {png}")


if __name__ == "__main__":
    main()
