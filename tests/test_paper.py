"""The paper's model: Tables 1-4 as one material table, and the built scenes."""

import math
import warnings

import numpy as np
import pytest
from scipy.spatial import cKDTree

from jaxdraw.engine import simulate
from jaxdraw.engine.particles import disk_mass
from jaxdraw.draw import geometry, scenes, paper
from jaxdraw.draw.geometry import ModelOutline


@pytest.fixture(scope="module")
def paper_layout():
    return scenes.build_scene(scenes.paper_setup())


def test_built_scene_has_the_23_walls_numbered_as_figure_2(paper_layout):
    lay, o = paper_layout, paper_layout.setup.outline
    scene = lay.scene
    assert scene.n_walls == 23 == len(lay.walls)
    for k, w in enumerate(geometry.walls(o)):
        assert w.number == k + 1
        np.testing.assert_allclose(scene.wall_start[k], w.start)
        np.testing.assert_allclose(scene.wall_end[k], w.end)
    # 1 and 23 the side walls, vertical at x = 0 and x = 1.68 m.
    for row, x in ((0, 0.0), (22, 1.68)):
        assert scene.wall_start[row, 0] == pytest.approx(x) and scene.wall_end[row, 0] == pytest.approx(x)
    # 3, 6, ..., 21 the drawpoints: 8 cm openings on y = 0, 24 cm apart.
    rows = np.asarray(geometry.drawpoint_numbers(o)) - 1
    assert list(rows + 1) == [3, 6, 9, 12, 15, 18, 21]
    np.testing.assert_allclose(scene.wall_start[rows, 1], 0.0)
    np.testing.assert_allclose(scene.wall_end[rows, 1], 0.0)
    np.testing.assert_allclose(scene.wall_end[rows, 0] - scene.wall_start[rows, 0], 0.08)
    np.testing.assert_allclose(np.diff(0.5 * (scene.wall_start[rows, 0] + scene.wall_end[rows, 0])), 0.24)
    assert np.all(scene.wall_material == scenes.WALL)


def test_wall_12_is_opened_and_its_neighbours_keep_their_corners(paper_layout):
    lay = paper_layout
    assert lay.drawpoint == 12
    assert lay.drawpoint_x == pytest.approx(0.84)
    skip = lay.scene.wall_skip_start
    # Wall 12 is a polyline of its own, and wall 13 starts a new one, so once
    # 12 is gone both edges of the opening are corners that act.
    assert not skip[11] and not skip[12] and not skip[0]
    assert skip[np.setdiff1d(np.arange(23), [0, 11, 12])].all()
    assert np.all(np.isinf(lay.scene.wall_remove_at))


def test_sink_lies_just_below_the_opened_drawpoint(paper_layout):
    (x0, y0, x1, y1), = paper_layout.scene.sinks
    assert paper_layout.sink == (x0, y0, x1, y1)
    assert y1 == pytest.approx(0.0) and y0 < 0
    assert x0 <= 0.80 and x1 >= 0.88
    assert x1 - x0 < 0.24 - 0.08  # no wider than the gap to the neighbouring drawpoints' ridges


def test_barrier_is_a_bonded_chain_with_the_table_3_modulus(paper_layout):
    lay, s = paper_layout, paper_layout.setup
    b = lay.scene.bonds
    nb = len(lay.barrier_slots)
    np.testing.assert_array_equal(b.i, lay.barrier_slots[:-1])
    np.testing.assert_array_equal(b.j, lay.barrier_slots[1:])
    rb = s.barrier_radius
    assert rb == paper.BARRIER_RADIUS_TEXT == 0.015
    np.testing.assert_allclose(lay.scene.radius[lay.barrier_slots], rb)
    np.testing.assert_allclose(b.normal_stiffness, 5e7 / (2 * rb))  # kn_bar = E / (R1 + R2)
    np.testing.assert_allclose(b.shear_stiffness, b.normal_stiffness)  # kappa = 1e6 / 1e6
    assert np.all(np.isinf(b.tensile_strength)) and np.all(np.isinf(b.shear_strength))
    # The chain spans the model with the gap between neighbours: one more would not fit.
    pitch = 2 * rb * (1 + s.barrier_gap)
    assert 2 * rb + (nb - 1) * pitch <= s.outline.width < 2 * rb + nb * pitch


def test_table_3_radius_variant_is_the_stiff_case(paper_layout):
    thin = scenes.build_scene(scenes.paper_setup(barrier_radius=paper.TABLE_3.radius))
    assert paper.TABLE_3.radius == 0.0015
    assert len(thin.barrier_slots) > 9 * len(paper_layout.barrier_slots)
    ids = range(len(scenes.MATERIALS))
    dt_text = simulate.estimate_dt(paper_layout.scene, ids)
    dt_table = simulate.estimate_dt(thin.scene, ids)
    assert dt_table < dt_text / 3


def test_stage_1_generation_fills_the_band_without_overlap_at_the_starting_radius(paper_layout):
    lay, s = paper_layout, paper_layout.setup
    o, r = s.outline, s.ore_radius
    p = lay.scene.position[lay.ore_slots]
    expected = s.generation_fraction * scenes.interior_area(o, s.generation_top) / (math.pi * r * r)
    assert len(p) == round(expected)
    assert p[:, 0].min() >= r - 1e-12 and p[:, 0].max() <= o.width - r + 1e-12
    assert p[:, 1].min() >= s.generation_bottom + r - 1e-12 and p[:, 1].max() <= s.generation_top - r + 1e-12
    d, _ = cKDTree(p).query(p, k=2)
    assert d[:, 1].min() >= 2 * r * s.relax_radius - 1e-12
    np.testing.assert_array_equal(lay.scene.material[lay.ore_slots], scenes.ORE_DEPOSIT)
    assert lay.capacity > lay.scene.n_particles


def test_interior_area_matches_the_outline():
    o = ModelOutline()
    h = o.ridge_height
    solid = (o.n_drawpoints - 1) * (o.drawpoint_spacing - 2 * o.drawpoint_half_width) * h / 2 + 2 * o.end_run * h / 2
    assert scenes.interior_area(o, 1.3) == pytest.approx(o.width * 1.3 - solid, rel=1e-6)


def test_one_material_table_for_every_stage():
    s = scenes.paper_setup()
    mats = s.materials()
    assert tuple(m.name for m in mats) == scenes.MATERIALS
    deposit, ore, barrier, waste, wall = mats
    assert (deposit.kn, deposit.friction, deposit.rolling_resistance, deposit.density) == (5e7, 0.3, 0.0, 2800.0)
    assert (ore.kn, ore.friction, ore.rolling_resistance, ore.density) == (5e7, 0.5, 0.5, 2800.0)
    assert (barrier.kn, barrier.friction, barrier.density) == (1e7, 0.4, 2000.0)
    assert dataclass_values(waste, skip="name") == dataclass_values(ore, skip="name")
    assert (wall.kn, wall.ks, wall.friction) == (1e7, 1e7, 0.5)
    scaled = s.replace(stiffness_scale=0.1).materials()
    for a, b in zip(mats, scaled):
        assert b.kn == pytest.approx(0.1 * a.kn) and b.ks == pytest.approx(0.1 * a.ks)
        assert (b.friction, b.density, b.rolling_resistance) == (a.friction, a.density, a.rolling_resistance)


def test_ore_disk_mass_is_the_engine_s_disk_mass_bit_for_bit():
    for s in (scenes.paper_setup(), scenes.quick_setup()):
        m = s.ore_disk_mass()
        assert isinstance(m, float)
        assert m == s.ore_table.density * math.pi * s.ore_radius**2 * s.thickness  # rho pi r^2 t
        assert m == float(disk_mass(s.ore_radius, s.ore_table.density, s.thickness))


def dataclass_values(obj, skip):
    import dataclasses

    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj) if f.name != skip}


def test_quick_scene_keeps_the_paper_s_disks_opening_and_materials():
    p, q = scenes.paper_setup(), scenes.quick_setup()
    assert q.tables == p.tables
    assert q.ore_radius == p.ore_radius and q.barrier_radius == p.barrier_radius
    assert q.outline.drawpoint_half_width == p.outline.drawpoint_half_width
    assert q.outline.ridge_height == p.outline.ridge_height
    ratio = q.outline.ore_height / p.outline.ore_height
    assert q.bond_modulus == pytest.approx(p.bond_modulus * ratio**3)
    lay = scenes.build_scene(q)
    assert lay.drawpoint == geometry.centre_drawpoint(q.outline) == 6
    assert lay.scene.n_walls == q.outline.n_walls == 11
    assert len(lay.ore_slots) < len(scenes.build_scene(p).ore_slots) / 5


def test_setup_skin_reaches_the_scene_and_the_engine(tmp_path):
    q = scenes.quick_setup()
    assert q.skin is None
    default = scenes.build_scene(q).scene
    assert default.skin is None  # the engine's default: 0.5 mean radius
    with warnings.catch_warnings():
        # The scene holds the barrier where it will go, over the ore, but the
        # draw's stages never start deep overlaps: no cap, and no warning.
        warnings.simplefilter("error")
        model = simulate.build(default).model
    assert model.skin == pytest.approx(0.5 * np.mean(default.radius))
    assert model.displacement_limit is None

    r, rb = q.ore_radius, q.barrier_radius
    wide = scenes.build_scene(q.replace(skin=1.5 * r)).scene
    assert wide.skin == 1.5 * r
    # The barrier's few larger disks are searched apart, so the cell is the
    # ore's, 2 r + skin: larger with the skin, and so is its capacity.
    assert wide.cell_capacity == scenes._cell_capacity(r, r, 1.5 * r) > default.cell_capacity
    side = 2 * r + 1.5 * r
    assert wide.cell_capacity == min(math.ceil((side / (2 * r) + 1) ** 2) + 2,
                                     math.ceil(side * math.sqrt(2) / (1.8 * r)) ** 2 + 1)
    model = simulate.build(wide).model
    assert model.skin == pytest.approx(1.5 * r)
    assert model.large is not None and model.large.radius == pytest.approx(r) and rb > 1.25 * r
    assert len(model.large.slots) == q.barrier_count() and model.large.reach == 2
    assert 2 * r + 1.5 * r <= model.grid.cell_size < 2 * rb + 1.5 * r
    assert model.grid.cell_capacity == wide.cell_capacity
    # a checkpoint keeps the split
    from jaxdraw.draw import checkpoints

    checkpoints.write_checkpoint(tmp_path, {"model": model})
    back = checkpoints.load_checkpoint(tmp_path)["model"].large
    assert (back.radius, back.reach) == (model.large.radius, model.large.reach)
    np.testing.assert_array_equal(back.slots, model.large.slots)
    # Nothing else of the scene depends on the skin.
    np.testing.assert_array_equal(wide.position, default.position)
    np.testing.assert_array_equal(wide.radius, default.radius)


@pytest.mark.parametrize("changes, message", [
    (dict(chunk_time=0.03), "divide"),
    (dict(generation_top=1.2), "trim height"),
    (dict(local_damping=1.0), "local_damping"),
    (dict(outline=ModelOutline(n_drawpoints=6, width=1.5)), "odd"),
    (dict(max_draws=0), "max_draws"),
    (dict(skin=0.0), "skin"),
    (dict(skin=-0.001), "skin"),
    (dict(skin=math.nan), "skin"),
])
def test_setup_rejects_inconsistent_values(changes, message):
    with pytest.raises(ValueError, match=message):
        scenes.paper_setup(**changes)


def test_unknown_scene_name():
    with pytest.raises(ValueError, match="quick, paper|paper, quick"):
        scenes.setup("mine")
    assert scenes.setup("quick").name == "quick" and scenes.setup("paper").name == "paper"
