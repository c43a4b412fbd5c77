"""Rotating walls: the geometry follows the circle, the surface velocity at the
contact point enters the contact law, a disk on a tilting plank slides at
tan(angle) = friction, and scenes without rotation step as before."""

from pathlib import Path

import jax
import numpy as np
import pytest

from conftest import scene_of, tol
from jaxdraw.engine import simulate
from jaxdraw.engine.materials import Material
from jaxdraw.engine.scene import SceneError
from jaxdraw.engine.scenefile import scene_from_dict
from jaxdraw.engine.walls import wall_positions

DATA = Path(__file__).resolve().parent / "data"


def run_observed(scene, n_steps, observe):
    sim = simulate.build(scene)
    step = simulate.make_step(sim.model)
    final, seen = jax.jit(lambda p, s: simulate.rollout(step, p, s, n_steps, observe=lambda x: observe(sim, x)))(
        sim.params, sim.state)
    return sim, final, jax.tree_util.tree_map(np.asarray, seen)


def materials(mu=0.3, rolling=0.0):
    return [Material(name="ore", kn=1e6, ks=1e6, friction=mu, density=2500.0, rolling_resistance=rolling),
            Material(name="steel", kn=1e6, ks=1e6, friction=mu, rolling_resistance=rolling)]


def test_end_points_follow_the_circle_about_a_translating_centre(precision):
    """a(t) = c0 + v t + R(w t)(a0 - c0), to rounding, over two turns."""
    c0, v, w = np.array([0.05, 0.0]), np.array([0.01, -0.02]), 40.0
    a0, b0 = np.array([0.05, 0.02]), np.array([0.15, 0.02])
    scene = scene_of(materials(), {"position": [[2.0, 2.0]], "radius": 0.01, "material": "ore"},
                     [{"points": [a0, b0], "material": "steel", "velocity": v,
                       "rotation": {"center": c0, "angular_velocity": w}}],
                     precision=precision, domain=(-3.0, -3.0, 3.0, 3.0))
    sim, _, (t, a, b) = run_observed(
        scene, 2000, lambda sim, s: (s.time, *wall_positions(sim.model.walls, s.time)))
    t = t.astype(float)
    assert w * t[-1] > 4 * np.pi
    rot = np.stack([np.stack([np.cos(w * t), -np.sin(w * t)], -1), np.stack([np.sin(w * t), np.cos(w * t)], -1)], -2)
    centre = c0 + t[:, None] * v
    for got, p0 in ((a, a0), (b, b0)):
        want = centre + np.einsum("tij,j->ti", rot, p0 - c0)
        # float32: the angle w t (up to 20 rad) rounds to 2e-6 rad, 2e-7 m at 0.1 m
        np.testing.assert_allclose(got[:, 0], want, rtol=0, atol=tol(precision, 5e-7, 1e-14))
        np.testing.assert_allclose(np.linalg.norm(got[:, 0] - centre, axis=1), np.linalg.norm(p0 - c0),
                                   rtol=0, atol=tol(precision, 1e-7, 1e-15))


def test_the_surface_velocity_at_the_contact_point_builds_the_shear(precision):
    """A fixed disk on a plank turning about the disk's centre: the gap stays
    R - U, and the surface slides past the contact point (R - U/2 from the
    centre) at w (R - U/2), so F_s = ks w (R - U/2) dt per step up to mu kn U."""
    r, u, w, mu = 0.01, 2e-4, 0.5, 0.3
    scene = scene_of(materials(mu), {"position": [[0.0, 0.0]], "radius": r, "material": "ore", "fixed": [True]},
                     [{"points": [[-0.05, -(r - u)], [0.05, -(r - u)]], "material": "steel",
                       "rotation": {"center": (0.0, 0.0), "angular_velocity": w}}],
                     precision=precision, domain=(-0.2, -0.2, 0.2, 0.2))
    sim, _, shear = run_observed(scene, 400, lambda sim, s: s.wall_contacts.shear[0])
    k_s, k_n = 0.5e6, 0.5e6  # each entity's stiffness in series
    per_step = k_s * w * (r - u / 2) * sim.model.dt
    limit = mu * k_n * u
    steps = np.arange(1, 401)
    want = np.minimum(per_step * steps, limit)
    assert want[-1] == limit and want[0] < limit / 20  # both regimes are in the run
    np.testing.assert_allclose(shear, want, rtol=tol(precision, 2e-4, 1e-9), atol=limit * tol(precision, 1e-5, 1e-12))


def test_a_disk_on_a_tilting_plank_slides_at_tan_angle_equal_to_friction(precision):
    """A plank turns slowly (0.2 rad/s) about the point a disk rests on; the
    disk, kept from rolling (mu_r = 1 > mu) and co-rotating from the start,
    holds with F_s = m g sin(theta) until tan(theta) = mu = 0.3, then slides."""
    mu, r, w = 0.3, 0.01, 0.2
    m = 2500.0 * np.pi * r**2
    u = m * 9.81 / 0.5e6
    scene = scene_of(materials(mu, rolling=1.0),
                     {"position": [[0.0, r - u]], "radius": r, "material": "ore",
                      "angular_velocity": [w], "velocity": [[-w * (r - u), 0.0]]},
                     [{"points": [[-0.1, 0.0], [0.1, 0.0]], "material": "steel",
                       "rotation": {"center": (0.0, 0.0), "angular_velocity": w}}],
                     gravity=(0.0, -9.81), local_damping=0.7, precision=precision, domain=(-0.3, -0.3, 0.3, 0.3))
    sim, _, (t, x, shear) = run_observed(scene, 8000, lambda sim, s: (s.time, s.position[0], s.wall_contacts.shear[0]))
    t, x, shear = t.astype(float), x.astype(float), shear.astype(float)
    theta = w * t
    # Position along the plank from the pivot: 0 while the disk holds (to its
    # elastic shear displacement mu m g / ks = 5e-6 m).
    along = x[:, 0] * np.cos(theta) + x[:, 1] * np.sin(theta)
    holds = np.tan(theta) < 0.95 * mu
    slides = np.tan(theta) > 1.05 * mu
    assert holds.sum() > 1000 and slides.sum() > 100
    assert np.max(np.abs(along[holds])) < 1e-5
    np.testing.assert_allclose(shear[holds] / (m * 9.81 * np.cos(theta[holds])), np.tan(theta[holds]), atol=0.01)
    assert np.abs(along[-1]) > 1e-4
    onset = theta[np.argmax(np.abs(shear) >= mu * m * 9.81 * np.cos(theta) * (1 - 1e-3))]
    assert np.tan(onset) == pytest.approx(mu, rel=0.01)


def test_scene_files_take_a_rotation_and_check_it():
    base = {"simulation": {"duration": 0.1},
            "materials": {"ore": {"kn": 1e6, "ks": 1e6, "density": 2500.0}, "steel": {"kn": 1e6, "ks": 1e6}},
            "particles": [{"material": "ore", "position": [[0.0, 0.5]], "radius": 0.01}]}

    def wall(**rotation):
        return base | {"walls": [{"material": "steel", "points": [[0.0, 0.0], [1.0, 0.0]], "rotation": rotation}]}

    scene = scene_from_dict(wall(center=[0.5, 0.0], angular_velocity=-2.0))
    np.testing.assert_array_equal(scene.wall_motion.rotation_center, [[0.5, 0.0]])
    assert scene.wall_motion.angular_velocity.tolist() == [-2.0]
    assert scene_from_dict(base).wall_motion is None
    for bad, field in (({"center": [0.5, 0.0]}, "walls[0].rotation.angular_velocity: is required"),
                       ({"center": [0.5], "angular_velocity": 1.0}, "walls[0].rotation.center: must be [x, y]"),
                       ({"center": [0.5, 0.0], "angular_velocity": "fast"}, "walls[0].rotation.angular_velocity: must be a number"),
                       ({"centre": [0.5, 0.0], "angular_velocity": 1.0}, "walls[0].rotation.centre: unknown key; did you mean center?")):
        with pytest.raises(SceneError, match="^" + field.replace("[", r"\[").replace("]", r"\]").replace("?", r"\?")):
            scene_from_dict(wall(**bad))
    with pytest.raises(SceneError, match=r"^walls\[0\]\.rotation: must be a table"):
        scene_from_dict(base | {"walls": [{"material": "steel", "points": [[0.0, 0.0], [1.0, 0.0]], "rotation": 2.0}]})


SCOPES = ("wall_rotation", "servo")


def scopes(scene):
    sim = simulate.build(scene)
    text = jax.jit(simulate.make_step(sim.model)).lower(sim.params, sim.state).as_text(debug_info=True)
    return {s for s in SCOPES if f"/{s}/" in text}


def test_only_a_scene_with_rotating_walls_traces_the_rotation():
    line = {"points": [[-0.1, -0.02], [0.1, -0.02]], "material": "steel"}
    disk = {"position": [[0.0, 0.0]], "radius": 0.01, "material": "ore"}
    assert scopes(scene_of(materials(), disk, [line | {"velocity": (0.1, 0.0)}])) == set()
    rotating = line | {"rotation": {"center": (0.0, 0.0), "angular_velocity": 1.0}}
    assert scopes(scene_of(materials(), disk, [rotating])) == {"wall_rotation"}
    # an angular velocity of 0 is no rotation
    still = line | {"rotation": {"center": (0.0, 0.0), "angular_velocity": 0.0}}
    assert scopes(scene_of(materials(), disk, [still])) == set()


def reference_scene(precision):
    """40 disks in a box with a moving lid and a wall removed at 10 ms (the
    scene of tests/data/walls_reference.npz)."""
    return scene_from_dict({
        "simulation": {"duration": 0.05, "precision": precision, "seed": 3, "gravity": [0.0, -9.81],
                       "local_damping": 0.1, "max_displacement": 0.1},
        "materials": {"ore": {"kn": 1e6, "ks": 5e5, "friction": 0.4, "density": 2500.0, "normal_damping": 0.1},
                      "steel": {"kn": 1e6, "ks": 1e6, "friction": 0.3}},
        "generate": [{"material": "ore", "count": 40, "radius": [0.004, 0.006], "region": [0.0, 0.0, 0.1, 0.08]}],
        "walls": [{"material": "steel", "points": [[0.0, 0.1], [0.0, -0.001], [0.1, -0.001], [0.1, 0.1]]},
                  {"material": "steel", "points": [[0.02, 0.09], [0.08, 0.09]], "velocity": [0.1, -0.4]},
                  {"material": "steel", "points": [[0.05, 0.0], [0.05, 0.02]], "remove_at": 0.01}],
    })


def test_a_scene_without_rotation_or_servo_steps_bit_for_bit_as_before(precision):
    """400 steps of the reference scene give the positions, velocities, spins
    and wall shear forces the step gave before rotating and servo walls
    existed (recorded with this jax version; other versions may round
    differently)."""
    ref = np.load(DATA / "walls_reference.npz")
    if str(ref["jax_version"]) != jax.__version__:
        pytest.skip(f"reference recorded with jax {ref['jax_version']}, running {jax.__version__}")
    sim = simulate.build(reference_scene(precision))
    # The recording's disk-pair law: jax.numpy (the compiled loop rounds otherwise, and by the
    # processor: tests/test_native_pairs.py holds it to this law).
    step = simulate.make_step(sim.model.replace(pair_law="xla"))
    final, _ = jax.jit(lambda p, s: simulate.rollout(step, p, s, 400))(sim.params, sim.state)
    for key in ("position", "velocity", "angular_velocity"):
        np.testing.assert_array_equal(np.asarray(getattr(final, key)), ref[f"{precision}_{key}"])
    np.testing.assert_array_equal(np.asarray(final.wall_contacts.shear), ref[f"{precision}_wall_shear"])
