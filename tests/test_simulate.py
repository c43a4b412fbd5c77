"""The built step: only the scene's physics is traced; the host loop's checks."""

import dataclasses

import jax
import numpy as np
import pytest

from conftest import ore, scene_of, wall
from jaxdraw.engine import simulate
from jaxdraw.engine.scene import BondSpec

SCOPES = ("walls", "sinks", "bonds", "rolling_resistance", "normal_dashpot", "shear_dashpot", "local_damping")


def traced_scopes(scene):
    """The named scopes of the scene's step, its disk pairs under the jax.numpy law (the compiled loop,
    jaxdraw.engine.native_pairs, takes the same switches as constants: tests/test_native_pairs.py)."""
    sim = simulate.build(scene)
    model = sim.model.replace(pair_law="xla")
    text = jax.jit(simulate.make_step(model)).lower(sim.params, sim.state).as_text(debug_info=True)
    return {s for s in SCOPES if s in text}


def two_disks(**mat):
    return {"position": [[0.0, 0.0], [0.03, 0.0]], "radius": 0.01, "material": "ore"}


def test_plain_scene_traces_no_optional_physics():
    assert traced_scopes(scene_of([ore()], two_disks())) == set()


def test_each_feature_appears_only_when_the_scene_uses_it():
    full = scene_of(
        [ore(rolling_resistance=0.5, normal_damping=0.2, shear_damping=0.1), wall()],
        two_disks(),
        [{"points": [[-1.0, -0.5], [1.0, -0.5]], "material": "wall"}],
        sinks=((-1.0, -2.0, 1.0, -1.0),), local_damping=0.7,
        bonds=BondSpec(i=np.array([0]), j=np.array([1]), normal_stiffness=np.array([1e9]),
                       shear_stiffness=np.array([1e9]), radius_multiplier=np.array([1.0]),
                       tensile_strength=np.array([np.inf]), shear_strength=np.array([np.inf])),
    )
    assert traced_scopes(full) == set(SCOPES)
    only_rolling = scene_of([ore(rolling_resistance=0.5)], two_disks())
    assert traced_scopes(only_rolling) == {"rolling_resistance"}


def test_sink_removes_and_records(precision=None):
    scene = scene_of(
        [ore()],
        {"position": [[0.0, 0.0], [0.5, 0.0]], "radius": 0.01, "velocity": [[0.0, -1.0], [0.0, 0.0]], "material": "ore"},
        sinks=((-0.1, -1.0, 0.1, -0.05),), duration=0.1, output_interval=0.01, domain=(-1.0, -1.0, 1.0, 1.0),
    )
    result = simulate.run(scene, progress=False)
    t_removed = result.removed_time[0]
    # Centre enters the sink at y = -0.05: free fall from v = -1 m/s.
    assert t_removed == pytest.approx(0.05 / 1.0, abs=2e-3)
    assert np.isnan(result.removed_time[1])
    assert not result.alive[-1, 0] and result.alive[-1, 1]
    assert result.summary["removed"] == 1


def test_escaping_particles_stop_the_run_with_their_ids():
    scene = scene_of(
        [ore()],
        {"position": [[0.0, 0.0], [0.3, 0.0], [0.6, 0.0]], "radius": 0.01,
         "velocity": [[0.0, 0.0], [0.0, 0.0], [40.0, 0.0]], "material": "ore"},
        duration=0.1, output_interval=0.01, domain=(-1.0, -1.0, 1.0, 1.0),
    )
    with pytest.raises(simulate.SimulationError, match=r"particles 2 left the domain"):
        simulate.run(scene, progress=False)


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_run_keeps_its_precision(precision):
    scene = scene_of([ore()], two_disks(), precision=precision, duration=1e-3, output_interval=5e-4)
    result = simulate.run(scene, progress=False)
    assert result.state.position.dtype == np.dtype(precision)
    assert result.position.dtype == np.dtype(precision)
    assert len(result.time) == result.position.shape[0] == result.summary["frames"]


def test_spawn_and_remove_between_chunks():
    """Slots taken out and brought back between chunks: no history leaks from
    the old disk to the new one, the new disk falls from rest, nothing recompiles."""
    mat = ore(friction=0.5)
    scene = scene_of(
        [mat, wall()],
        {"position": [[0.0, 0.01], [0.05, 0.01], [0.1, 0.01]], "radius": 0.01, "material": "ore",
         "velocity": [[0.3, 0.0], [0.0, 0.0], [0.0, 0.0]]},
        [{"points": [[-1.0, 0.0], [1.0, 0.0]], "material": "wall"}],
        gravity=(0.0, -9.81), capacity=5, duration=1.0, output_interval=0.01, domain=(-1.0, -1.0, 1.0, 1.0),
    )
    sim = simulate.build(scene)
    runner = simulate.Runner(sim.model, sim.params, steps_per_frame=50, frames_per_chunk=4)
    state, _ = runner.advance(sim.state, 4)
    assert float(np.abs(np.asarray(state.wall_contacts.shear)).max()) > 0  # disk 0 slides with friction
    state = simulate.remove(runner.model, state, [0])
    assert not bool(state.alive[0]) and np.isfinite(float(state.removed_time[0]))
    state = simulate.spawn(runner.model, state, [0, 3], [[0.5, 0.2], [0.7, 0.2]], [0.01, 0.01], [0, 0])
    of_slot_0 = np.asarray(state.wall_contacts.i) == 0
    assert float(np.abs(np.asarray(state.wall_contacts.shear)[of_slot_0]).max(initial=0.0)) == 0.0
    compiled = runner._compiled
    t0 = float(state.time)
    state, frames = runner.advance(state, 4)
    assert runner._compiled is compiled
    assert bool(state.alive[0]) and bool(state.alive[3]) and not bool(state.alive[4])
    fall = 0.2 - frames.position[:, 3, 1]
    t = (np.arange(1, 5) * 50 * runner.model.dt)
    np.testing.assert_allclose(fall, 0.5 * 9.81 * t**2, rtol=2e-2)
    assert np.isnan(float(state.removed_time[0]))
    with pytest.raises(simulate.SimulationError, match="alive"):
        simulate.spawn(runner.model, state, [1], [[0.3, 0.2]], [0.01], [0])
    assert t0 > 0


def test_spawn_refuses_a_disk_larger_than_the_cells_find_and_takes_one_at_the_limit():
    """The cells are sized by the scene's largest disk (2 R + skin): a spawned
    disk larger than (cell - skin) / 2 could touch a disk two cells away, which
    the 3 x 3 search never meets, so spawn refuses it in words; two disks at the
    limit, overlapping, are listed and pushed apart."""
    import jax

    scene = scene_of(
        [ore(), wall()],
        {"position": [[0.0, 0.01], [0.05, 0.01], [0.1, 0.01]], "radius": 0.01, "material": "ore"},
        [{"points": [[-1.0, 0.0], [1.0, 0.0]], "material": "wall"}],
        gravity=(0.0, 0.0), capacity=5, domain=(-1.0, -1.0, 1.0, 1.0), skin=0.002,
    )
    sim = simulate.build(scene)
    model = sim.model
    assert model.large is None
    limit = 0.5 * (model.grid.cell_size - model.skin)
    assert limit == pytest.approx(0.01)
    with pytest.raises(simulate.SimulationError, match=r"slot 4, whose disks may be at most 0\.01 m"):
        simulate.spawn(model, sim.state, [3, 4], [[0.5, 0.5], [0.7, 0.5]], [0.01, 0.013], [0, 0])
    state = simulate.spawn(model, sim.state, [3, 4], [[0.5, 0.5], [0.5 + 1.9 * limit, 0.5]], [limit, limit], [0, 0])
    state = jax.jit(lambda s: simulate.rollout(simulate.make_step(model), sim.params, s, 50)[0])(state)
    gap = float(np.linalg.norm(np.asarray(state.position[4] - state.position[3])))
    assert gap > 1.9 * limit + 1e-5  # they met: the overlap pushed them apart


def test_host_loop_steps_equal_the_differentiable_rollout():
    """advance_steps (nested while loops, for speed) takes exactly the steps
    of rollout (a scan with a rebuild check in each step), rebuilds included."""
    import jax

    scene = scene_of(
        [ore(rolling_resistance=0.3, normal_damping=0.2), wall()],
        {"position": [[0.0, 0.03], [0.0205, 0.036], [0.05, 0.02]], "radius": 0.01, "material": "ore",
         "velocity": [[0.5, 0.0], [-0.3, -0.1], [0.0, 0.0]]},
        [{"points": [[-0.1, 0.0], [0.2, 0.0]], "material": "wall"}],
        gravity=(0.0, -9.81), skin=0.001,
    )
    sim = simulate.build(scene)
    fast = jax.jit(lambda s: simulate.advance_steps(sim.model, sim.params, s, 700))(sim.state)
    slow = jax.jit(lambda s: simulate.rollout(simulate.make_step(sim.model), sim.params, s, 700)[0])(sim.state)
    assert int(fast.rebuilds) == int(slow.rebuilds) > 3
    for a, b in zip(jax.tree_util.tree_leaves(fast), jax.tree_util.tree_leaves(slow)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


# ---------------------------------------------------- compensated sums, displacement cap

EXTRA_SCOPES = ("compensated_sums", "displacement_limit")


def extra_scopes(scene):
    sim = simulate.build(scene)
    text = jax.jit(simulate.make_step(sim.model)).lower(sim.params, sim.state).as_text(debug_info=True)
    return {s for s in EXTRA_SCOPES if s in text}


def deep_pair():
    """Two disks overlapping by 0.8 of a radius."""
    return {"position": [[0.0, 0.0], [0.012, 0.0]], "radius": 0.01, "material": "ore"}


def test_only_float32_steps_carry_kahan_corrections():
    assert extra_scopes(scene_of([ore()], two_disks(), precision="float32")) == {"compensated_sums"}
    assert extra_scopes(scene_of([ore()], two_disks(), precision="float64")) == set()


def test_deep_initial_overlaps_turn_on_the_displacement_cap_with_a_warning():
    with pytest.warns(UserWarning, match="overlaps up to 0.80 of a radius"):
        assert extra_scopes(scene_of([ore()], deep_pair())) == {"displacement_limit"}
    assert simulate.deepest_overlap(scene_of([ore()], deep_pair())) == pytest.approx(0.8)
    # Off when asked, and never for a scene without deep overlaps.
    assert extra_scopes(scene_of([ore()], deep_pair(), max_displacement=0)) == set()
    assert extra_scopes(scene_of([ore()], two_disks())) == set()


def test_displacement_cap_bounds_each_step_and_is_counted():
    scene = scene_of([ore()], deep_pair(), max_displacement=0.05, duration=2e-3, output_interval=1e-3)
    result = simulate.run(scene, progress=False)
    moved = np.linalg.norm(np.diff(result.position, axis=0), axis=-1)
    steps_per_frame = round(1e-3 / result.summary["dt"])
    assert np.all(moved <= 0.05 * 0.01 * steps_per_frame * (1 + 1e-9))
    assert result.summary["displacement_limit"] == 0.05
    assert result.summary["limited_disk_steps"] > 0
    free = simulate.run(scene_of([ore()], deep_pair(), max_displacement=0, duration=2e-3, output_interval=1e-3),
                        progress=False)
    assert free.summary["limited_disk_steps"] == 0
    assert np.max(np.linalg.norm(np.diff(free.position, axis=0), axis=-1)) > np.max(moved)


def test_a_state_saved_without_the_newer_fields_is_completed():
    """Checkpoints written before wall faces and compensated sums existed load
    with those fields None; complete_state gives them their starting values and
    the step's structure, so a resumed run compiles and steps."""
    scene = scene_of([ore(), wall()], {"position": [[0.0, 0.0101]], "radius": 0.01, "material": "ore"},
                     [{"points": [[-1.0, 0.0], [1.0, 0.0]], "material": "wall"}], precision="float32",
                     gravity=(0.0, -9.81))
    sim = simulate.build(scene)
    wc = sim.state.wall_contacts
    old = sim.state.replace(wall_contacts=type(wc)(wc.i, wc.j, wc.shear, wc.rolling), position_error=None,
                            time_error=None)
    done = simulate.complete_state(sim.model, old)
    assert jax.tree_util.tree_structure(done) == jax.tree_util.tree_structure(sim.state)
    step = jax.jit(simulate.make_step(sim.model))
    after = step(sim.params, done)
    assert jax.tree_util.tree_structure(after) == jax.tree_util.tree_structure(done)
    assert simulate.complete_state(sim.model, sim.state) is sim.state


def two_materials_on_a_wall():
    """Two ores of different density resting into a floor (overlapping it and
    each other), under gravity and moving: every energy term is nonzero."""
    return scene_of(
        [ore(), ore(name="heavy", density=5000.0), wall()],
        {"position": [[0.0, 0.0099], [0.0215, 0.0119]], "radius": [0.01, 0.012], "material": ["ore", "heavy"],
         "velocity": [[0.1, 0.0], [0.0, -0.2]], "angular_velocity": [3.0, 0.0]},
        [{"points": [[-1.0, 0.0], [1.0, 0.0]], "material": "wall"}],
        gravity=(0.0, -9.81), thickness=0.5,
    )


def test_mass_and_inertia_of_each_slot_are_a_disks():
    sim = simulate.build(two_materials_on_a_wall())
    mass, inertia = (np.asarray(a) for a in simulate.mass_and_inertia(sim.model, sim.params, sim.state))
    r = np.array([0.01, 0.012])
    expected = np.array([2800.0, 5000.0]) * np.pi * r**2 * 0.5
    np.testing.assert_allclose(mass, expected, rtol=1e-14)
    np.testing.assert_allclose(inertia, 0.5 * expected * r**2, rtol=1e-14)


def test_energy_budget_is_kinetic_plus_gravitational_plus_elastic():
    import jax.numpy as jnp

    from jaxdraw.engine.energy import energy_budget_fn

    sim = simulate.build(two_materials_on_a_wall())
    m, p, s = sim.model, sim.params, sim.state
    budget, scale = (float(v) for v in energy_budget_fn(m)(p, s))
    kinetic = float(simulate.kinetic_energy(m, p, s))
    gravitational = float(simulate.gravitational_energy(m, p, s))
    elastic = float(simulate.elastic_energy(m, p, s))
    assert kinetic > 0 and gravitational != 0 and elastic > 0
    assert budget == pytest.approx(kinetic + gravitational + elastic, rel=1e-12)
    mass, _ = simulate.mass_and_inertia(m, p, s)
    assert scale == pytest.approx(float(jnp.sum(mass * 9.81 * 2 * s.radius)), rel=1e-12)


def test_list_bookkeeping_is_one_pytree_read_through_the_state():
    from jaxdraw.engine.state import LIST_FIELDS, ListKeeping

    sim = simulate.build(two_materials_on_a_wall())
    state = sim.state
    assert isinstance(state.lists, ListKeeping)
    assert not set(LIST_FIELDS) & {f.name for f in dataclasses.fields(state)}
    for name in LIST_FIELDS:
        assert getattr(state, name) is getattr(state.lists, name)
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.overflow = 1
    # a step writes the grouped pytree; replace() takes the fields by name too
    after = jax.jit(simulate.make_step(sim.model))(sim.params, state)
    assert int(after.lists.rebuilds) == 1 and not bool(after.rebuild)
    again = after.replace(rebuild=np.ones((), bool), position=after.position)
    assert bool(again.lists.rebuild) and again.lists.rebuilds is after.lists.rebuilds
    assert jax.tree_util.tree_structure(again) == jax.tree_util.tree_structure(after)


def test_a_state_pickled_with_loose_list_fields_unpickles_grouped():
    """Draw checkpoints pickle states; one written when the lists' bookkeeping
    were six fields of State loads into the grouped form, and steps."""
    import pickle

    from jaxdraw.engine.state import LIST_FIELDS, State

    sim = simulate.build(two_materials_on_a_wall())
    saved = jax.tree_util.tree_map(np.asarray, sim.state)
    old = object.__new__(State)  # as State was: the six fields in its instance dict
    vars(old).update({k: v for k, v in vars(saved).items() if k != "lists"})
    vars(old).update({k: getattr(saved.lists, k) for k in LIST_FIELDS})
    data = pickle.dumps(old, protocol=pickle.HIGHEST_PROTOCOL)
    assert b"reference_position" in data and b"ListKeeping" not in data
    state = pickle.loads(data)
    assert type(state) is State and not set(LIST_FIELDS) & set(vars(state))
    assert jax.tree_util.tree_structure(state) == jax.tree_util.tree_structure(saved)
    for a, b in zip(jax.tree_util.tree_leaves(state), jax.tree_util.tree_leaves(saved)):
        np.testing.assert_array_equal(a, b)
    done = simulate.complete_state(sim.model, jax.tree_util.tree_map(jax.numpy.asarray, state))
    after = jax.jit(simulate.make_step(sim.model))(sim.params, done)
    assert int(after.rebuilds) == 1
    # and a state pickled now round-trips as it is
    back = pickle.loads(pickle.dumps(saved))
    assert jax.tree_util.tree_structure(back) == jax.tree_util.tree_structure(saved)


# ---------------------------------------------------- the pair list in chunks

def _pile(precision):
    """A 12 x 8 lattice of touching disks under gravity on a floor: every disk in contact."""
    xs, ys = np.meshgrid(np.arange(12) * 0.0199, 0.0101 + np.arange(8) * 0.0199)
    return scene_of(
        [ore(rolling_resistance=0.2, normal_damping=0.1), wall()],
        {"position": np.column_stack([xs.ravel(), ys.ravel()]).tolist(), "radius": 0.01, "material": "ore"},
        [{"points": [[-0.05, 0.0], [0.3, 0.0]], "material": "wall"}],
        gravity=(0.0, -9.81), skin=0.002, precision=precision)


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_the_pair_list_in_chunks_gives_the_same_contacts_and_forces(precision):
    from jaxdraw.engine import model as model_lib

    sim = simulate.build(_pile(precision))
    assert sim.model.pair_chunks == model_lib.PAIR_CHUNKS == 1  # one chain unless asked
    runs = {}
    for k in (1, 3):  # 3 chunks: uneven edges; the forces below take 4
        model = sim.model.replace(pair_chunks=k, pair_law="xla")  # the chunks are for the jax.numpy law
        runs[k] = jax.jit(lambda s, m=model: simulate.advance_steps(m, sim.params, s, 200))(sim.state)
    one = runs[1]
    assert int((one.contacts.j < sim.model.n).sum()) > 150
    tol = dict(float32=2e-6, float64=1e-13)[precision]
    three = runs[3]
    # The same pairs in the same order, the same history to rounding; positions within rounding
    # of the force sums' order (200 steps of a settled pile, far below the chaos of a flow).
    np.testing.assert_array_equal(np.asarray(three.contacts.i), np.asarray(one.contacts.i))
    np.testing.assert_array_equal(np.asarray(three.contacts.j), np.asarray(one.contacts.j))
    scale = float(np.abs(np.asarray(one.contacts.shear)).max())
    np.testing.assert_allclose(np.asarray(three.contacts.shear), np.asarray(one.contacts.shear), atol=tol * 50 * scale)
    drift = dict(float32=1e-5, float64=1e-12)[precision] * 0.01  # of a radius, after 200 steps
    np.testing.assert_allclose(np.asarray(three.position), np.asarray(one.position), atol=drift)
    # The forces at the start (every neighbour overlapping by 1e-4 m): equal to the rounding of their sums.
    from jaxdraw.engine import interactions, step as step_lib
    from jaxdraw.engine.lists import rebuild_lists

    start = rebuild_lists(sim.model, sim.state)
    table, mass, _, per_r2 = step_lib.contact_inputs(sim.model, sim.params, start)
    forces = {k: jax.jit(lambda s, m=sim.model.replace(pair_chunks=k, pair_law="xla"): interactions.particle_interactions(
        m, table, s, mass, per_r2))(start) for k in (1, 4)}
    (f1, t1, c1), (f4, t4, c4) = forces[1], forces[4]
    assert float(np.abs(np.asarray(f1)).max()) > 0
    np.testing.assert_allclose(np.asarray(f4), np.asarray(f1), atol=tol * 10 * float(np.abs(np.asarray(f1)).max()))
    np.testing.assert_allclose(np.asarray(t4), np.asarray(t1), atol=tol * 10 * float(np.abs(np.asarray(t1)).max()))
    for a, b in zip(jax.tree_util.tree_leaves(c4), jax.tree_util.tree_leaves(c1)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))  # the contact law entry by entry
