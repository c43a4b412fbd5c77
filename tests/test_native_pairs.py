"""The disk-pair law and the pair search as compiled loops (jaxdraw.engine.native_pairs, native_lists)
against the jax.numpy law and search.

The loop must be the same law: the same history entry by entry and the same forces on the disks, to the
rounding of their sums, for every optional part of the law, in float32 and float64; the same whatever the
number of threads or the list's spare room; the same derivatives (the loop borrows the jax.numpy law's);
and it must say clearly when it cannot be built. The search must make the same list, entry for entry.
"""

import dataclasses
import functools
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from conftest import ore, scene_of, wall
from jaxdraw.engine import interactions, native_lists, native_pairs, neighbors, simulate
from jaxdraw.engine import step as step_lib
from jaxdraw.engine.lists import rebuild_lists
from jaxdraw.engine.state import ContactList

pytestmark = pytest.mark.skipif(native_pairs.available() is not None or jax.default_backend() != "cpu",
                                reason=f"the compiled pair law is not available here: {native_pairs.available()}")

CASES = {
    # the peer scene's law: one material, a normal dashpot, m_c from rho pi t R^2
    "one material, normal dashpot": dict(materials=[ore(normal_damping=0.2), wall()], mixed=False),
    # every optional part, two disk materials (the pair table indexed per entry, m_c from the masses)
    "two materials, rolling, both dashpots": dict(
        materials=[ore(rolling_resistance=0.3, normal_damping=0.2, shear_damping=0.1),
                   ore(name="waste", kn=2e7, ks=1e7, friction=0.3, density=1800.0, rolling_resistance=0.1,
                       normal_damping=0.05, shear_damping=0.3), wall()], mixed=True),
    "no optional part": dict(materials=[ore(), wall()], mixed=False),
}


def _heap(precision, materials, mixed, nx=60, ny=40, seed=0):
    """A jittered lattice of 2,400 disks of two sizes, overlapping their neighbours, moving and spinning
    at random, on a floor: some 7,000 listed pairs, about half of them touching, some sliding."""
    rng = np.random.default_rng(seed)
    xs, ys = np.meshgrid(np.arange(nx) * 0.0197, 0.011 + np.arange(ny) * 0.0197)
    pos = np.column_stack([xs.ravel(), ys.ravel()]) + rng.uniform(-2e-4, 2e-4, (nx * ny, 2))
    n = len(pos)
    particles = {"position": pos.tolist(), "radius": rng.choice([0.0098, 0.0101], n).tolist(),
                 "velocity": rng.normal(0, 0.05, (n, 2)).tolist(), "angular_velocity": rng.normal(0, 5, n).tolist(),
                 "material": rng.choice(["ore", "waste"], n).tolist() if mixed else "ore"}
    return scene_of(materials, particles, [{"points": [[-0.05, 0.0], [1.3, 0.0]], "material": "wall"}],
                    gravity=(0.0, -9.81), skin=0.004, precision=precision)


@functools.lru_cache(maxsize=None)
def _developed(precision, case, **size):
    """The heap's model (jax.numpy law), params and its state after 60 steps (a shear and rolling history)."""
    sim = simulate.build(_heap(precision, **CASES[case], **size))
    model = sim.model.replace(pair_law="xla")
    state = jax.jit(lambda s: simulate.advance_steps(model, sim.params, s, 60))(sim.state)
    return model, sim.params, jax.jit(lambda s: rebuild_lists(model, s))(state)


def _pair_forces(model, params, state):
    table, mass, _, per_r2 = step_lib.contact_inputs(model, params, state)
    return interactions.particle_interactions(model, table, state, mass, per_r2)


@pytest.mark.parametrize("case", list(CASES))
def test_the_loop_is_the_jax_numpy_law_to_rounding(precision, case):
    model, params, state = _developed(precision, case)
    c = state.contacts
    touching = np.asarray((c.j < model.n) & (c.shear != 0))
    assert touching.sum() > 3000 and c.i.shape[0] > 4096  # enough entries for the loop to use its threads
    ref = jax.jit(lambda s: _pair_forces(model, params, s))(state)
    native = model.replace(pair_law="native")
    assert native_pairs.uses_native(native)
    got = jax.jit(lambda s: _pair_forces(native, params, s))(state)
    eps = float(jnp.finfo(state.position.dtype).eps)
    (f0, t0, c0), (f1, t1, c1) = ref, got
    for a, b, what in ((f1, f0, "force"), (t1, t0, "torque"), (c1.shear, c0.shear, "shear"),
                       (c1.rolling, c0.rolling, "rolling")):
        a, b = np.asarray(a), np.asarray(b)
        scale = float(np.abs(b).max())
        if what == "rolling" and not model.physics.rolling:
            assert scale == 0 and float(np.abs(a).max()) == 0
            continue
        assert scale > 0, what
        # entries: a few roundings of their law; sums onto the disks: of up to ~8 terms
        np.testing.assert_allclose(a, b, rtol=0, atol=64 * eps * scale, err_msg=what)
    np.testing.assert_array_equal(np.asarray(c1.i), np.asarray(c0.i))
    np.testing.assert_array_equal(np.asarray(c1.j), np.asarray(c0.j))
    # the history is cleared exactly where an entry does not touch
    np.testing.assert_array_equal(np.asarray(c1.shear) == 0, np.asarray(c0.shear) == 0)


def test_the_heap_puts_every_branch_of_the_law_to_work():
    """The comparison above covers the Coulomb cap and the rolling limit: in the mixed heap some
    contacts sit on each, others below."""
    from jaxdraw.engine.interactions import pair_contact_forces

    model, params, state = _developed("float64", "two materials, rolling, both dashpots")
    table, mass, _, _ = step_lib.contact_inputs(model, params, state)
    f, new, _ = pair_contact_forces(model, table, state, mass)
    c, mat = state.contacts, np.asarray(state.material)
    on = np.asarray(f.touching)
    i, j = np.asarray(c.i)[on], np.asarray(c.j)[on]
    q = mat[i] * model.n_materials + mat[j]
    linear = np.asarray(f.kn)[on] * np.asarray(f.overlap)[on]
    shear_cap = np.asarray(table.friction)[q] * linear
    capped = np.isclose(np.abs(np.asarray(new.shear)[on]), shear_cap, rtol=1e-12)
    assert 100 < capped.sum() < on.sum() - 100
    r = np.asarray(state.radius)
    rbar = r[i] * r[j] / (r[i] + r[j])
    rolling_cap = np.asarray(table.rolling_resistance)[q] * rbar * linear
    rolled = np.isclose(np.abs(np.asarray(new.rolling)[on]), rolling_cap, rtol=1e-12)
    assert 100 < rolled.sum() < on.sum() - 100
    assert len(np.unique(q)) == 4  # every pair of the two disk materials


def test_the_result_does_not_depend_on_the_number_of_threads(precision, monkeypatch):
    model, params, state = _developed(precision, "two materials, rolling, both dashpots")
    native = model.replace(pair_law="native")
    runs = []
    for threads in (1, 2, 16):
        monkeypatch.setattr(native_pairs, "MAX_THREADS", threads)
        runs.append(jax.jit(lambda s: _pair_forces(native, params, s))(state))
    for other in runs[1:]:
        for a, b in zip(jax.tree_util.tree_leaves(other), jax.tree_util.tree_leaves(runs[0])):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_the_result_does_not_depend_on_the_list_s_spare_room(precision):
    """Empty entries appended to the list (a larger capacity, as lists.grow leaves it) change no bit."""
    model, params, state = _developed(precision, "two materials, rolling, both dashpots")
    native = model.replace(pair_law="native")
    c, n = state.contacts, model.n
    extra = 5000
    empty = jnp.full((extra,), n, c.i.dtype)
    zeros = jnp.zeros((extra,), c.shear.dtype)
    roomy = state.replace(contacts=ContactList(jnp.concatenate([c.i, empty]), jnp.concatenate([c.j, empty]),
                                               jnp.concatenate([c.shear, zeros]), jnp.concatenate([c.rolling, zeros])))
    force, torque, new = jax.jit(lambda s: _pair_forces(native, params, s))(state)
    force2, torque2, new2 = jax.jit(lambda s: _pair_forces(native, params, s))(roomy)
    np.testing.assert_array_equal(np.asarray(force2), np.asarray(force))
    np.testing.assert_array_equal(np.asarray(torque2), np.asarray(torque))
    p = c.i.shape[0]
    np.testing.assert_array_equal(np.asarray(new2.shear)[:p], np.asarray(new.shear))
    np.testing.assert_array_equal(np.asarray(new2.shear)[p:], 0.0)


def test_a_list_with_empty_entries_among_its_filled_ones_gives_the_jax_numpy_law(precision):
    """The loop skips the empty entries after the last filled one; a list shaped otherwise (empty
    entries in the middle, a stale history on empty entries) gives the jax.numpy law's forces to
    rounding, and zero history on every empty entry."""
    model, params, state = _developed(precision, "two materials, rolling, both dashpots")
    c, n = state.contacts, model.n
    filled = int(np.sum(np.asarray(c.j) < n))
    # every 7th filled entry emptied in place (a stale history left on it) and listed again after the
    # empty ones
    hole = (jnp.arange(c.i.shape[0]) % 7 == 3) & (c.j < n)
    moved = np.asarray(hole)[:filled]

    def reshaped(a, left):
        return jnp.concatenate([jnp.where(hole, left, a), a[:filled][moved]])

    i, j = reshaped(c.i, n), reshaped(c.j, n)
    odd = state.replace(contacts=ContactList(i, j, reshaped(c.shear, 0.5), reshaped(c.rolling, 0.5)))
    assert int(np.asarray(hole).sum()) > 500 and int(np.asarray(j)[-1]) < n
    got = jax.jit(lambda s: _pair_forces(model.replace(pair_law="native"), params, s))(odd)
    ref = jax.jit(lambda s: _pair_forces(model, params, s))(odd)
    whole = jax.jit(lambda s: _pair_forces(model, params, s))(state)
    eps = float(jnp.finfo(state.position.dtype).eps)
    for a, b in ((got[0], ref[0]), (got[1], ref[1]), (got[0], whole[0])):
        scale = float(np.abs(np.asarray(b)).max())
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=64 * eps * scale)
    empty = np.asarray(j) >= n
    for new in (got[2].shear, got[2].rolling, ref[2].shear):
        assert np.all(np.asarray(new)[empty] == 0)


def test_steps_with_the_loop_stay_within_rounding_of_the_jax_numpy_law(precision):
    """200 steps of the heap (settling, not a flow): positions within a rounding-sized drift."""
    model, params, state = _developed(precision, "two materials, rolling, both dashpots")
    go = {law: jax.jit(lambda s, m=model.replace(pair_law=law): simulate.advance_steps(m, params, s, 200))(state)
          for law in ("xla", "native")}
    moved = float(np.abs(np.asarray(go["xla"].position) - np.asarray(state.position)).max())
    gap = float(np.abs(np.asarray(go["native"].position) - np.asarray(go["xla"].position)).max())
    assert moved > 1e-4
    assert gap < dict(float32=1e-3, float64=1e-9)[precision] * moved


def _loss(model, params, state, steps=10):
    """A smooth function of a short run: the squared speeds after ``steps`` steps (the lists as given)."""
    final, _ = simulate.rollout(simulate.make_step(model, rebuild=False), params, state, steps)
    return jnp.sum(final.velocity ** 2) + jnp.sum(final.angular_velocity ** 2) * 1e-4


def test_derivatives_through_the_loop_are_the_jax_numpy_laws(precision):
    model, params, state = _developed(precision, "two materials, rolling, both dashpots")
    eps = dict(float32=2e-4, float64=1e-9)[precision]
    # forward mode (float64: the rule is the same code in both precisions, and each compile costs
    # seconds): the derivative along the disks' stiffness
    forward = precision == "float64"
    direction = jax.tree_util.tree_map(jnp.zeros_like, params)
    direction = direction.replace(materials=direction.materials.replace(kn=jnp.ones_like(params.materials.kn) * 1e6))
    grads, tangents = {}, {}
    for law in ("xla", "native"):
        m = model.replace(pair_law=law)

        def both(p, v, t, m=m):
            loss = lambda q, u: _loss(m, q, state.replace(velocity=u))  # noqa: E731
            tangent = jax.jvp(lambda q: loss(q, v), (p,), (t,))[1] if forward else jnp.zeros(())
            return jax.grad(loss, argnums=(0, 1))(p, v), tangent

        grads[law], tangents[law] = jax.jit(both)(params, state.velocity, direction)
    g_kn = {law: np.asarray(g[0].materials.kn) for law, g in grads.items()}
    g_v = {law: np.asarray(g[1]) for law, g in grads.items()}
    assert np.abs(g_kn["xla"]).max() > 0 and np.abs(g_v["xla"]).max() > 0
    np.testing.assert_allclose(g_kn["native"], g_kn["xla"], rtol=eps * 10, atol=eps * np.abs(g_kn["xla"]).max())
    np.testing.assert_allclose(g_v["native"], g_v["xla"], rtol=0, atol=eps * np.abs(g_v["xla"]).max())
    if forward:
        assert float(tangents["xla"]) != 0
        np.testing.assert_allclose(float(tangents["native"]), float(tangents["xla"]), rtol=eps * 10)


def test_the_loop_maps_over_a_batch():
    model, params, state = _developed("float64", "one material, normal dashpot")
    native = model.replace(pair_law="native")
    kn = params.materials.kn
    batch = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), params)
    batch = batch.replace(materials=batch.materials.replace(kn=jnp.stack([kn, kn * 2])))
    mapped = jax.jit(jax.vmap(lambda p: _pair_forces(native, p, state)[0]))(batch)
    for k in range(2):
        one = jax.tree_util.tree_map(lambda x, k=k: x[k], batch)
        alone = jax.jit(lambda p: _pair_forces(native, p, state)[0])(one)
        np.testing.assert_array_equal(np.asarray(mapped[k]), np.asarray(alone))
    assert not np.array_equal(np.asarray(mapped[0]), np.asarray(mapped[1]))


@pytest.mark.parametrize("law", ["xla", "native"])
def test_two_disks_pressed_together_feel_kn_times_the_overlap(precision, law):
    """Closed form on both laws: at rest, overlapping by U, each disk feels k U along the line of centres
    (k the two stiffnesses in series), no shear and no moment."""
    overlap = 2e-4
    scene = scene_of([ore(kn=4e7, ks=3e7)], {"position": [[0.0, 0.0], [0.02 - overlap, 0.0]], "radius": 0.01,
                                            "material": "ore"}, precision=precision)
    sim = simulate.build(scene)
    model = sim.model.replace(pair_law=law)
    state = rebuild_lists(model, sim.state)
    force, torque, new = jax.jit(lambda s: _pair_forces(model, sim.params, s))(state)
    k = 4e7 * 4e7 / (4e7 + 4e7)
    rtol = dict(float32=1e-4, float64=1e-10)[precision]
    np.testing.assert_allclose(np.asarray(force)[0], [-k * overlap, 0.0], rtol=rtol, atol=rtol * k * overlap)
    np.testing.assert_allclose(np.asarray(force)[1], [k * overlap, 0.0], rtol=rtol, atol=rtol * k * overlap)
    np.testing.assert_array_equal(np.asarray(torque), 0.0)
    assert native_pairs.uses_native(model) == (law == "native")


@pytest.mark.parametrize("parts", [(), ("rolling", "normal_dashpot", "shear_dashpot")])
def test_the_step_calls_the_loop_with_the_scenes_switches(parts):
    """What a scene does not use is compiled out of the loop: its switches reach it as constants."""
    given = dict(rolling_resistance=0.5, normal_damping=0.2, shear_damping=0.1) if parts else {}
    scene = scene_of([ore(**given)], {"position": [[0.0, 0.0], [0.03, 0.0]], "radius": 0.01, "material": "ore"})
    sim = simulate.build(scene)
    text = jax.jit(simulate.make_step(sim.model.replace(pair_law="native"))).lower(sim.params, sim.state).as_text()
    calls = [line for line in text.splitlines() if "custom_call @jaxdraw_pair_law" in line]
    assert len(calls) == 1
    for name in ("rolling", "normal_dashpot", "shear_dashpot"):
        assert f"{name} = {'true' if name in parts else 'false'}" in calls[0]
    assert text.count("custom_call @jaxdraw_pair_search") == 1  # the rebuild's
    plain = jax.jit(simulate.make_step(sim.model.replace(pair_law="xla"))).lower(sim.params, sim.state).as_text()
    assert "jaxdraw_pair_law" not in plain and "jaxdraw_pair_search" not in plain


def _rebuilt(model, state):
    return jax.jit(lambda s: rebuild_lists(model, s))(state)


def _assert_same_lists(a, b):
    for name in ("i", "j", "shear", "rolling"):
        np.testing.assert_array_equal(np.asarray(getattr(b.contacts, name)), np.asarray(getattr(a.contacts, name)))
    np.testing.assert_array_equal(np.asarray(b.lists.needed), np.asarray(a.lists.needed))
    assert int(b.lists.overflow) == int(a.lists.overflow)


def test_the_compiled_search_makes_the_jax_numpy_search_s_list(precision):
    """Entry for entry, with the history carried over: disks moved by up to the skin since the last list
    (pairs lost, pairs made, pairs kept), some dead, one far outside the grid."""
    model, params, state = _developed(precision, "two materials, rolling, both dashpots")
    rng = np.random.default_rng(1)
    n = model.n
    x = np.asarray(state.position) + rng.uniform(-0.004, 0.004, (n, 2))
    x[7] = (1e9, -1e9)
    alive = np.asarray(state.alive).copy()
    alive[rng.choice(n, 40, replace=False)] = False
    moved = state.replace(position=jnp.asarray(x, state.position.dtype), alive=jnp.asarray(alive))
    ref = _rebuilt(model, moved)
    native = _rebuilt(model.replace(pair_law="native"), moved)
    _assert_same_lists(ref, native)
    old, new = state.contacts, ref.contacts
    key = lambda c: set(zip(np.asarray(c.i).tolist(), np.asarray(c.j).tolist())) - {(n, n)}  # noqa: E731
    kept, made = key(old) & key(new), key(new) - key(old)
    assert len(kept) > 3000 and len(made) > 100 and len(key(old) - key(new)) > 100
    assert np.count_nonzero(np.asarray(new.shear)) > 1000  # carried history
    assert int(ref.lists.overflow) == 0


def test_the_compiled_search_overflows_as_the_jax_numpy_search(precision):
    """A list and cells too small: the same flags, the same room reported as needed, the same first entries."""
    model, params, state = _developed(precision, "one material, normal dashpot")
    found = int(state.lists.needed[1])
    small = model.replace(neighbor_capacity=found // 2, grid=dataclasses.replace(model.grid, cell_capacity=2))
    ref = _rebuilt(small, state)
    _assert_same_lists(ref, _rebuilt(small.replace(pair_law="native"), state))
    bits = int(ref.lists.overflow)
    assert bits & int(neighbors.CELL_OVERFLOW) and bits & int(neighbors.PARTICLE_OVERFLOW)


def test_history_derivatives_through_the_compiled_search():
    """The history is gathered in jax.numpy: its derivatives are the jax.numpy search's."""
    model, params, state = _developed("float64", "two materials, rolling, both dashpots")
    weights = jnp.asarray(np.random.default_rng(2).normal(size=model.neighbor_capacity))

    def carried(shear, m):
        s = state.replace(contacts=dataclasses.replace(state.contacts, shear=shear))
        return jnp.sum(weights * rebuild_lists(m, s).contacts.shear)

    grads = [jax.jit(jax.grad(carried), static_argnums=1)(state.contacts.shear, m)
             for m in (model, model.replace(pair_law="native"))]
    assert np.count_nonzero(np.asarray(grads[0])) > 1000
    np.testing.assert_array_equal(np.asarray(grads[1]), np.asarray(grads[0]))


def test_scenes_with_large_disks_searched_apart_keep_the_jax_numpy_search():
    model, params, state = _developed("float64", "one material, normal dashpot")
    native = model.replace(pair_law="native")
    assert native_lists.uses_native(native)
    apart = native.replace(large=neighbors.LargeDisks(slots=np.asarray([0], np.int32), radius=0.0101, reach=2))
    assert not native_lists.uses_native(apart)


def test_the_library_is_built_once_per_source(tmp_path):
    first = native_pairs.build_library(tmp_path)
    stamp = first.stat().st_mtime_ns
    again = native_pairs.build_library(tmp_path)
    assert again == first and again.stat().st_mtime_ns == stamp
    assert [p.name for p in tmp_path.iterdir()] == [first.name]  # no half-written files left


def _child(code, **env):
    full = dict(os.environ, **env)
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          env=full, timeout=600)


_TWO_DISKS = """
    import warnings
    import jax
    from jaxdraw.engine import simulate
    from jaxdraw.engine.materials import Material
    from jaxdraw.engine.scene import make_scene
    scene = make_scene([Material(name="ore", kn=1e7, ks=1e7, density=2000.0)],
                       {"position": [[0.0, 0.0], [0.0199, 0.0]], "radius": 0.01, "material": "ore"},
                       gravity=(0.0, 0.0), duration=1.0)
    sim = simulate.build(scene)
    print("law", sim.model.pair_law)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = jax.jit(simulate.make_step(sim.model))(sim.params, sim.state)
    print("force x", float(out.velocity[1, 0]) > 0)
    for w in caught:
        print("warning", w.category.__name__, w.message)
"""


def test_without_a_compiler_auto_falls_back_and_says_so(tmp_path):
    done = _child(_TWO_DISKS, CXX=str(tmp_path / "no-such-compiler"), JAXDRAW_NATIVE_DIR=str(tmp_path / "lib"))
    assert done.returncode == 0, done.stderr
    assert "law auto" in done.stdout and "force x True" in done.stdout
    assert "warning RuntimeWarning" in done.stdout and "no C++ compiler found" in done.stdout


def test_without_a_compiler_native_is_an_error_that_says_why(tmp_path):
    done = _child(_TWO_DISKS, CXX=str(tmp_path / "no-such-compiler"), JAXDRAW_NATIVE_DIR=str(tmp_path / "lib"),
                  JAXDRAW_PAIR_LAW="native")
    assert done.returncode != 0
    assert "NativeBuildError" in done.stderr and "no C++ compiler found" in done.stderr


def test_a_misspelt_pair_law_is_refused_by_name():
    done = _child(_TWO_DISKS, JAXDRAW_PAIR_LAW="nativ")
    assert done.returncode != 0
    assert "JAXDRAW_PAIR_LAW='nativ'" in done.stderr and "auto, native, xla" in done.stderr


def test_xla_is_chosen_without_a_warning(tmp_path):
    done = _child(_TWO_DISKS, CXX=str(tmp_path / "no-such-compiler"), JAXDRAW_NATIVE_DIR=str(tmp_path / "lib"),
                  JAXDRAW_PAIR_LAW="xla")
    assert done.returncode == 0, done.stderr
    assert "law xla" in done.stdout and "warning" not in done.stdout
