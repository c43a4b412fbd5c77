"""calibration.draw_gradient: the criterion, the measured horizons and the refusal's wording, and
a tiny hopper on which forward mode agrees with a central difference over a short horizon and not
over a long one (float64)."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from calibration import draw_gradient as dg
from calibration.draw_params import DEFAULT_BOUNDS
from jaxdraw.engine import simulate
from jaxdraw.engine.materials import Material
from jaxdraw.engine.scene import make_scene

FITTED = ("ore.friction", "ore.rolling_resistance", "bond_modulus")


def test_horizons_cover_what_the_draw_fits():
    assert set(FITTED) <= set(DEFAULT_BOUNDS)  # the names calibrate draw knows
    assert set(dg.HORIZONS) == set(FITTED)
    for h in dg.HORIZONS.values():
        assert h.steps > 0 and h.ms > 0
        assert h.share_of_draw < 1  # the point of the refusal: every horizon is shorter than one draw
        assert h.section.startswith("Summary")


def test_refusal_names_every_parameter_and_quotes_horizons():
    text = dg.refusal(["rolling_resistance", "friction", "bond_modulus", "draw_damping"])
    lines = text.splitlines()
    for name, full in (("rolling_resistance", "ore.rolling_resistance"), ("friction", "ore.friction"),
                       ("bond_modulus", "bond_modulus")):
        line, = [ln for ln in lines if ln.startswith(f"- {name}:")]
        h = dg.HORIZONS[full]
        steps, ms, share = re.search(r"at most (\d+) steps \(([\d.]+) ms, ([\d.]+)% of one draw\)", line).groups()
        assert int(steps) == h.steps
        assert float(ms) == pytest.approx(h.ms, abs=0.05)
        assert float(share) == pytest.approx(100 * h.share_of_draw, abs=0.05)
    bond, = [ln for ln in lines if ln.startswith("- bond_modulus:")]
    assert "`calibrate bond-modulus`" in bond
    damping, = [ln for ln in lines if ln.startswith("- draw_damping:")]
    assert "no horizon measured" in damping
    assert "--method lm" in lines[-1]
    assert f"{dg.FIRST_OBSERVABLE:g} s" in lines[0]


def test_informative_horizon_criterion():
    d = np.full(100, 0.01)
    assert dg.informative_horizon(d) == 100
    d[60:] = 1.0
    assert dg.informative_horizon(d) == 60
    d[80] = 0.0  # one chance agreement at step 81: its window (steps 73-81) fails
    assert dg.informative_horizon(d) == 60
    d[:3] = 0.5  # a kink at the start does not hide the agreement after it
    assert dg.informative_horizon(d) == 60
    assert dg.informative_horizon(np.ones(10)) == 0
    # The nearest difference: a one-sided one where the rollout has a kink.
    assert dg.local_disagreement(1.0, 0.5, 1.02, 0.0) == pytest.approx(0.02 / 1.02)
    assert dg.disagreement(0.0, 0.0) == 0.0


N_STEPS = 1500  # one compiled rollout length: settling runs it twice, the discharge once
SHORT = 50


def tiny_hopper():
    """~14 disks packed just above a trap door in a V hopper, float64."""
    ore = Material(name="ore", kn=1e7, ks=1e7, friction=0.5, density=2500.0)
    wall = Material(name="wall", kn=1e7, ks=1e7, friction=1.0)
    rng = np.random.default_rng(1)
    pos = []
    for row in range(3):
        y = 0.0052 + row * 0.0098
        half = 0.02 + 0.8 * y - 0.0055
        xs = np.arange(-half, half + 1e-9, 0.0102) + (0.0051 if row % 2 else 0.0)
        pos += [(x, y) for x in xs if abs(x) <= half]
    pos = np.asarray(pos)
    radius = rng.uniform(0.004, 0.0048, len(pos))
    walls = [{"points": [[-0.1, 0.1], [-0.02, 0.0]], "material": "wall"},
             {"points": [[0.02, 0.0], [0.1, 0.1]], "material": "wall"},
             {"points": [[-0.02, 0.0], [0.02, 0.0]], "material": "wall"}]  # the door, last
    n = len(pos)
    return make_scene([ore, wall], {"position": pos, "radius": radius, "material": "ore"}, walls,
                      sinks=((-0.2, -0.2, 0.2, -0.03),), gravity=(0.0, -9.81), duration=1.0,
                      precision="float64", local_damping=0.7, domain=(-0.2, -0.2, 0.2, 0.2),
                      neighbor_capacity=6 * n, wall_capacity=3 * n, cell_capacity=12)


def test_forward_mode_agrees_with_differences_short_not_long():
    scene = tiny_hopper()
    assert 10 <= scene.n_particles <= 20
    sim = simulate.build(scene)
    step = simulate.make_step(sim.model)

    def drawn_mass(params, state):
        mass, _ = simulate.mass_and_inertia(sim.model, params, state)
        return jnp.sum(mass * jax.nn.sigmoid((-0.01 - state.position[:, 1]) / 0.0025))

    def with_friction(params, mu):
        m = params.materials
        return params.replace(materials=m.replace(friction=m.friction.at[0].set(mu)))

    @jax.jit
    def run(params, state):
        """The drawn mass after 1..N_STEPS steps, its derivative wrt the ore's friction, the final
        state: one compile serves settling, the differences and forward mode."""
        def rollout(mu):
            final, obs = simulate.rollout(step, with_friction(params, mu), state, N_STEPS,
                                          observe=lambda s: drawn_mass(params, s))
            return obs, final

        mu = params.materials.friction[0]
        return jax.jvp(rollout, (mu,), (jnp.ones_like(mu),), has_aux=True)

    state = sim.state
    for _ in range(2):  # settle on the door
        _, _, state = run(sim.params, state)
    opened = sim.params.replace(local_damping=jnp.zeros_like(sim.params.local_damping),
                                wall_remove_at=sim.params.wall_remove_at.at[-1].set(state.time))
    mu, h = 0.5, dg.FD_STEP * 0.5
    obs, tangent, final = run(opened, state)
    assert int(final.overflow) == 0
    plus, minus = (np.asarray(run(with_friction(opened, mu + s * h), state)[0]) for s in (1, -1))
    central = (plus - minus) / (2 * h)
    tangent = np.asarray(tangent)
    # Friction moves the drawn mass (the disks are in contact and leaving), by a derivative the
    # difference reproduces over the short horizon ...
    assert abs(central[SHORT - 1]) > 1e-9
    assert dg.disagreement(tangent[SHORT - 1], central[SHORT - 1]) < dg.AGREE
    assert dg.informative_horizon(dg.disagreement(tangent, central)) >= SHORT
    # ... and not over the long one: chaos makes them differ by order 1.
    assert float(obs[-1] - obs[0]) > 0  # the disks are draining
    assert dg.disagreement(tangent[-1], central[-1]) > 0.5


def test_horizons_are_the_docs_measurements():
    """HORIZONS copy docs/gradient_horizon.md's summary table (the shortest over each parameter's
    observables, float64 rows of the hopper and the barrier with its fill of disks)."""
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[1] / dg.DOC).read_text()
    shortest = {}
    for line in doc.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) == 8 and cells[0] in FITTED and cells[2] in ("hopper", "barrier"):
            steps, ms = int(cells[3]), float(cells[4])
            if cells[0] not in shortest or steps < shortest[cells[0]][0]:
                shortest[cells[0]] = (steps, ms)
    assert set(shortest) == set(FITTED)
    for name, (steps, ms) in shortest.items():
        assert dg.HORIZONS[name].steps == steps
        assert dg.HORIZONS[name].ms == pytest.approx(ms, abs=0.05)


def test_quick_dt_is_the_quick_scenes_step():
    """QUICK_DT (hand-copied from the benchmark) turns the horizons' ms into steps: it must be the step
    the quick draw takes, from the draw's own build."""
    from jaxdraw.draw import scenes
    from jaxdraw.draw.run import build_simulation

    dt = float(build_simulation(scenes.build_scene(scenes.quick_setup())).model.dt)
    assert dg.QUICK_DT == pytest.approx(dt, rel=1e-3)
