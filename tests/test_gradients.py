"""Derivatives through rollouts: against central differences, finite at
touching and coincident disks, forward mode, and checkpointed memory."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from conftest import ore, scene_of, wall
from jaxdraw.engine import simulate


def glancing_scene(precision="float64"):
    """Two disks in an oblique frictional collision, one of them then grazing a wall."""
    r = 0.01
    mat = ore(friction=0.4, rolling_resistance=0.2, normal_damping=0.1, shear_damping=0.05)
    return scene_of(
        [mat, wall(friction=0.3)],
        {"position": [[0.0, 0.03], [0.0205, 0.036]], "radius": r, "material": "ore",
         "velocity": [[0.5, 0.0], [-0.3, -0.1]], "angular_velocity": [5.0, 0.0]},
        [{"points": [[-0.1, 0.0], [0.1, 0.0]], "material": "wall"}],
        precision=precision, gravity=(0.0, -9.81), dt=2e-5,
    )


def observable_fn(sim, n_steps=300, checkpoint_every=None):
    step = simulate.make_step(sim.model)

    def f(params, state):
        final, _ = simulate.rollout(step, params, state, n_steps, checkpoint_every=checkpoint_every)
        return final.position[0, 0] + 2 * final.position[1, 1] + 0.01 * final.angular_velocity[1]

    return f


FIELDS = ["kn", "ks", "friction", "rolling_resistance", "density", "normal_damping", "shear_damping"]


@pytest.fixture(scope="module")
def glancing():
    sim = simulate.build(glancing_scene())
    f = jax.jit(observable_fn(sim))
    return sim, f, jax.jit(jax.grad(f, argnums=(0, 1), allow_int=True))


@pytest.mark.parametrize("field", FIELDS)
def test_material_gradients_equal_central_differences(glancing, field):
    sim, f, grad = glancing
    g_params, _ = grad(sim.params, sim.state)
    g = getattr(g_params.materials, field)[0]
    base = getattr(sim.params.materials, field)
    h = 1e-6 * float(base[0])

    def shifted(sign):
        arr = base.at[0].add(sign * h)
        return f(sim.params.replace(materials=sim.params.materials.replace(**{field: arr})), sim.state)

    fd = (shifted(1) - shifted(-1)) / (2 * h)
    assert np.isfinite(float(g))
    assert float(g) == pytest.approx(float(fd), rel=1e-4, abs=1e-9 * max(1.0, abs(float(fd))))


def test_initial_state_gradient_equals_central_difference(glancing):
    sim, f, grad = glancing
    _, g_state = grad(sim.params, sim.state)
    h = 1e-7
    for (i, k) in [(0, 0), (1, 1)]:
        def shifted(sign):
            v = sim.state.velocity.at[i, k].add(sign * h)
            return f(sim.params, sim.state.replace(velocity=v))

        fd = (shifted(1) - shifted(-1)) / (2 * h)
        assert float(g_state.velocity[i, k]) == pytest.approx(float(fd), rel=1e-4)


def test_forward_mode_equals_reverse_mode(glancing):
    sim, f, grad = glancing
    g_params, _ = grad(sim.params, sim.state)
    tangent = jax.tree_util.tree_map(jnp.zeros_like, sim.params)
    tangent = tangent.replace(materials=tangent.materials.replace(kn=jnp.ones_like(sim.params.materials.kn)))
    _, jvp = jax.jvp(lambda p: f(p, sim.state), (sim.params,), (tangent,))
    assert float(jvp) == pytest.approx(float(jnp.sum(g_params.materials.kn)), rel=1e-8)


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("gap, cap", [(0.0, "auto"), ("coincident", 0), ("coincident", "auto")])
def test_gradients_finite_for_touching_and_coincident_disks(precision, gap, cap):
    """Coincident disks overlap by 2 R: "auto" puts the displacement cap in the
    step, 0 leaves it out; the gradient is finite either way."""
    r = 0.01
    second = [0.0, 0.0] if gap == "coincident" else [2 * r, 0.0]
    scene = scene_of([ore(rolling_resistance=0.1, normal_damping=0.2)],
                     {"position": [[0.0, 0.0], second], "radius": r}, precision=precision, dt=1e-5,
                     max_displacement=cap)
    if cap == "auto" and gap == "coincident":
        with pytest.warns(UserWarning, match="capped"):
            sim = simulate.build(scene)
        assert sim.model.displacement_limit == 0.1
    else:
        sim = simulate.build(scene)
        assert sim.model.displacement_limit is None
    f = observable_fn(sim, n_steps=20)
    g_params, g_state = jax.jit(jax.grad(f, argnums=(0, 1), allow_int=True))(sim.params, sim.state)
    for leaf in jax.tree_util.tree_leaves((g_params, g_state.position, g_state.velocity)):
        if jnp.issubdtype(leaf.dtype, jnp.floating):
            assert bool(jnp.all(jnp.isfinite(leaf)))


def test_checkpointed_rollout_gives_the_same_gradient(glancing):
    sim, _, grad = glancing
    g_plain, _ = grad(sim.params, sim.state)
    f_ck = observable_fn(sim, checkpoint_every=30)
    g_ck, _ = jax.jit(jax.grad(f_ck, argnums=(0, 1), allow_int=True))(sim.params, sim.state)
    np.testing.assert_allclose(np.asarray(g_ck.materials.kn), np.asarray(g_plain.materials.kn), rtol=1e-10)


def temp_bytes(sim, n_steps, checkpoint_every):
    f = observable_fn(sim, n_steps=n_steps, checkpoint_every=checkpoint_every)
    compiled = jax.jit(jax.grad(f)).lower(sim.params, sim.state).compile()
    return compiled.memory_analysis().temp_size_in_bytes


def test_checkpointing_slows_memory_growth(glancing):
    """Reverse-mode memory: 16x more steps cost ~16x without checkpoints; with
    segments of sqrt(steps) (32 states stored, one segment of 32 recomputed)
    1,024 steps cost about what 64 plain steps do."""
    sim, _, _ = glancing
    short, long = temp_bytes(sim, 64, None), temp_bytes(sim, 1024, None)
    assert long / short > 8
    assert temp_bytes(sim, 1024, 32) / short < long / short / 4
