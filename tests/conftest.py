"""Shared helpers: every physics test runs in float32 and float64 where the
numerics matter, with tolerances keyed by dtype (as jax-md does)."""

import os
import shutil
import tempfile

import jax
import numpy as np
import pytest

import jaxdraw.engine  # noqa: F401  (turns on x64 so a test can choose its precision)
from jaxdraw.engine import compile_cache, simulate
from jaxdraw.engine.materials import Material
from jaxdraw.engine.scene import make_scene

jax.config.update("jax_numpy_rank_promotion", "raise")

# The persistent compilation cache, as the command lines use it, for every test: the suite's goes to
# a folder of its own, not the user's. The process that makes it (pytest-xdist's controller, or pytest
# alone) sets it before any worker starts, so the workers and their child processes share it, and a
# program compiled by one test (the tiny draw's step, a calibration member's) is loaded by the others.
# It is removed at the end of the session.
_OWN_CACHE = "JAXDRAW_CACHE_DIR" not in os.environ
if _OWN_CACHE:
    os.environ["JAXDRAW_CACHE_DIR"] = tempfile.mkdtemp(prefix="jaxdraw-test-cache-")
compile_cache.enable()


def pytest_unconfigure(config):
    if _OWN_CACHE:  # the process that made it (xdist's workers inherit the variable, so are not)
        shutil.rmtree(os.environ["JAXDRAW_CACHE_DIR"], ignore_errors=True)

PRECISIONS = ("float32", "float64")


@pytest.fixture(params=PRECISIONS)
def precision(request):
    return request.param


def strict_json(text: str):
    """json.loads that fails on the non-standard tokens NaN, Infinity and -Infinity."""
    import json

    def refuse(token):
        raise AssertionError(f"invalid JSON token {token}")

    return json.loads(text, parse_constant=refuse)


def tiny_setup(**changes):
    """A draw of a 24 cm model with a few hundred disks: every stage in seconds (tests only)."""
    from jaxdraw.draw import scenes
    from jaxdraw.draw.geometry import ModelOutline

    outline = ModelOutline(width=0.24, n_drawpoints=1, drawpoint_spacing=0.24, drawpoint_half_width=0.04,
                           ridge_height=0.08, wall_height=0.26, ore_height=0.14)
    base = dict(name="tiny", outline=outline, generation_top=0.16, relax_steps=4, settle_time_max=0.5,
                draw_interval=0.1, max_draws=3, min_draw_mass=0.0, fill_mass=0.5, layer_spacing=0.04,
                bond_modulus=1e5)
    base.update(changes)
    return scenes.quick_setup(**base)


def tiny_scene():
    """(setup, layout, Simulation, state) of the tiny draw as DrawRun builds it: the barrier out."""
    from jaxdraw.draw import scenes

    s = tiny_setup()
    lay = scenes.build_scene(s)
    sim = simulate.build(lay.scene, materials_for_fill=tuple(range(len(scenes.MATERIALS))))
    return s, lay, sim, simulate.remove(sim.model, sim.state, lay.barrier_slots)


def wait_for_file(path, child, timeout=300.0):
    """Poll until ``path`` exists; fail if the child process ends first or time runs out."""
    import time

    end = time.monotonic() + timeout
    while not path.exists():
        if child.poll() is not None:
            pytest.fail(f"the run ended before {path} appeared: {child.communicate()}")
        if time.monotonic() > end:
            child.kill()
            pytest.fail(f"no {path} after {timeout} s")
        time.sleep(0.02)


def tol(precision, f32, f64):
    return f32 if precision == "float32" else f64


def ore(**kw):
    base = dict(name="ore", kn=5e7, ks=5e7, friction=0.5, density=2800.0)
    base.update(kw)
    return Material(**base)


def wall(**kw):
    base = dict(name="wall", kn=1e7, ks=1e7, friction=0.5)
    base.update(kw)
    return Material(**base)


def scene_of(materials, particles, walls=(), **settings):
    settings.setdefault("gravity", (0.0, 0.0))
    settings.setdefault("duration", 1.0)
    return make_scene(materials, particles, walls, **settings)


def rollout_states(scene, n_steps, observe):
    """Run n_steps of a scene's step and record observe(state) after each."""
    sim = simulate.build(scene)
    step = jax.jit(simulate.make_step(sim.model))
    out = []
    state = sim.state
    for _ in range(n_steps):
        state = step(sim.params, state)
        out.append(jax.tree_util.tree_map(np.asarray, observe(state)))
    return sim, state, out


def trajectory(scene, n_steps, fields=("position", "velocity", "angular_velocity")):
    """Arrays [n_steps, ...] of the requested state fields, via one scan."""
    sim = simulate.build(scene)

    @jax.jit
    def go(params, state):
        return simulate.rollout(
            simulate.make_step(sim.model), params, state, n_steps,
            observe=lambda s: {f: getattr(s, f) for f in fields} | {"time": s.time},
        )

    final, obs = go(sim.params, sim.state)
    return sim, final, jax.tree_util.tree_map(np.asarray, obs)
