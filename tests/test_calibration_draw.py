"""calibrate draw: parameters by name, targets, weights from the seed scatter, and the
twin experiment on a tiny draw (the bond modulus from the barrier's sag: the fit comes
from a factor 10 away to its truth, and its stated uncertainty covers it), through the
library and the command line."""

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from calibration import draw_calibration, draw_fit, draw_objectives, draw_params
from calibration.lm import CalibrationInputError
from calibration.userdata import DataFileError
from conftest import strict_json, tiny_setup
from jaxdraw.draw import paper, scenes

# One worker builds this module's module-scoped fixtures (pyproject's --dist loadgroup).
pytestmark = pytest.mark.xdist_group("calibration_draw")

# --------------------------------------------------------------------------
# Names, bounds, setups


def test_material_numbers_by_name_and_existing_setups_unchanged():
    q = scenes.quick_setup()
    assert q.replace() == q and scenes.setup("quick") == q
    a = q.replace(rolling_resistance=0.2, **{"barrier.friction": 0.3})
    assert a.ore_table.rolling_resistance == 0.2 and a.value("ore.rolling_resistance") == 0.2
    assert a.barrier_table.friction == 0.3 and a.tables[scenes.WASTE] == q.tables[scenes.WASTE]
    assert a.materials()[scenes.ORE].rolling_resistance == 0.2
    # The scene's arrays are those of before for an unchanged setup.
    one, two = scenes.build_scene(q), scenes.build_scene(scenes.setup("quick", **{}))
    assert np.array_equal(one.scene.position, two.scene.position)
    assert one.scene.materials == two.scene.materials


@pytest.mark.parametrize("bad, words", [
    (dict(rolling_resistence=0.1), "did you mean 'rolling_resistance'"),
    ({"ore.frictoin": 0.1}, "did you mean 'ore.friction'"),
    (dict(friction=-0.1), "friction must be a number >= 0"),
    ({"wall.normal_stiffness": 0.0}, "must be a positive number"),
    (dict(friction=0.1, **{"ore.friction": 0.2}), "the same number"),
])
def test_bad_setup_names_and_values_fail_with_words(bad, words):
    with pytest.raises(ValueError, match=words):
        scenes.quick_setup().replace(**bad)


def test_parameters_bounds_and_scale():
    s = tiny_setup()
    rr, E, kn = draw_params.parameters(["rolling_resistance", "bond_modulus", "ore.normal_stiffness"], s)
    assert (rr.low, rr.high, rr.log) == (0.0, 1.0, False)
    assert E.log and E.internal(1e7) == pytest.approx(7.0) and E.external(12.0) == E.high  # clipped
    assert kn.log and kn.low == pytest.approx(s.ore_table.normal_stiffness / 10)
    cases = [(["rolling_resistence"], None, "did you mean"), (["max_draws"], None, "whole number"),
             (["precision"], None, "not a number a calibration can change"),
             (["bond_modulus"], {"bond_modulus": (1e9, 1e6)}, "low < high"),
             (["bond_modulus"], {"bond_modulus": (0.0, 1e6)}, "log scale"),
             (["friction"], {"bond_modulus": (1e6, 1e9)}, "which is not fitted"),
             (["friction", "ore.friction"], None, "named twice"), ([], None, "at least one")]
    for names, bounds, words in cases:
        with pytest.raises(CalibrationInputError, match=words):
            draw_params.parameters(names, s, bounds)
    with pytest.raises(CalibrationInputError, match="NAME=LOW:HIGH"):
        draw_params.parse_bounds("bond_modulus=1e6")


def test_setup_file(tmp_path):
    f = tmp_path / "s.json"
    f.write_text(json.dumps({"max_draws": 2, "outline": {"ore_height": 0.38}, "ore.friction": 0.4}))
    s = draw_calibration.setup_from_json(f, scenes.quick_setup())
    assert (s.max_draws, s.outline.ore_height, s.outline.width, s.ore_table.friction) == (2, 0.38, 0.64, 0.4)
    for bad, words in (({"max_drawz": 1}, "did you mean 'max_draws'"), ({"outline": {"wdth": 1}}, "wdth"),
                       ([1], "one JSON object")):
        f.write_text(json.dumps(bad))
        with pytest.raises(CalibrationInputError, match=words):
            draw_calibration.setup_from_json(f, scenes.quick_setup())


# --------------------------------------------------------------------------
# Targets and weights


def _obs(mass, height, top=None, H=0.4):
    return draw_objectives.Observables(np.asarray(mass, float), np.asarray(height, float), top, H,
                                       np.array([2, 2, 2]), np.array([0.05, 0.15, 0.25]),
                                       np.array([0.06, 0.04, 0.02]), float(mass[-1]), 0.0)


def test_member_vectors_are_interpolations_of_the_members_curve():
    o = _obs([0, 2, 4], [0, 0.1, 0.3], top=4.0)
    h = draw_objectives.Target("height", [1.0, 3.0, 9.0], [0, 0, 0], [0, 0, 0], 0.01)
    assert np.allclose(draw_objectives.member_vector(h, o), [0.05, 0.2, 0.3])  # held at its last height
    rel = draw_objectives.Target("relative_height", [0.25, 0.75], [0, 0], [0, 0], 0.01)
    assert np.allclose(draw_objectives.member_vector(rel, o), [0.05 / 0.4, 0.2 / 0.4])
    no_top = _obs([0, 2, 4], [0, 0.1, 0.3])
    assert np.all(np.isnan(draw_objectives.member_vector(rel, no_top)))
    dm = draw_objectives.Target("draw_mass", [1, 2, 3], [0, 0, 0], [0, 0, 0], 0.5)
    assert np.allclose(draw_objectives.member_vector(dm, o), [2, 4, np.nan], equal_nan=True)
    b = draw_objectives.Target("boundary", [0.1, 0.3], [0, 0], [0, 0], 0.01, column_height=0.3)
    assert np.allclose(draw_objectives.member_vector(b, o), [0.05, 0.0])


def test_paper_targets_are_tables_5_and_6_in_relative_form():
    rel, bnd = draw_objectives.paper_targets(scenes.quick_setup())
    assert rel.x.size == paper.TOP_DRAW and rel.x[0] == pytest.approx(84 / 1403)
    assert rel.value[0] == pytest.approx(0.23 / 1.28) and rel.value[-1] == pytest.approx(1.28 / 1.28)
    assert bnd.relative and bnd.value[0] == 0.0 and bnd.x[0] == pytest.approx((126.54 - 3.54) / 128)
    with pytest.raises(CalibrationInputError, match="gives no target"):
        draw_objectives.paper_targets(scenes.quick_setup(), ["castro"])


def test_scatter_sigma_is_the_standard_error_of_the_seed_mean():
    t = draw_objectives.Target("height", [1, 2], [0, 0], [0.0, 0.3], 0.4)
    per_seed = np.array([[[1.0, 2.0], [3.0, 2.0]], [[5.0, 1.0], [5.0, 3.0]]])  # [P=2, S=2, K=2]
    s2 = np.array([(1 + 1 + 0 + 0) / 2, (0 + 0 + 1 + 1) / 2])  # pooled over the points, one dof each
    expected = np.sqrt(s2 / 2 + np.array([0.0, 0.3])**2 + 0.4**2)
    assert np.allclose(draw_objectives.scatter_sigma([t], per_seed, 2), expected)


def _accumulated(rng, shape):
    """Numbers accumulated from independent unit increments, as the mass drawn after each draw."""
    return np.cumsum(rng.normal(0.0, 1.0, shape), axis=-1)


def test_scatter_covariance_pools_the_correlation_between_draws():
    # Accumulated sums of K unit increments: covariance min(i, j) between numbers i and j (1-based).
    rng = np.random.default_rng(5)
    K, S = 4, 4000
    per_seed = _accumulated(rng, (2, S, K)) + np.array([[[0.0]], [[7.0]]])  # two points, their own means
    t = draw_objectives.Target("draw_mass", np.arange(1, K + 1), np.zeros(K), np.full(K, 0.5), 0.1)
    cov = draw_objectives.scatter_covariance([t], per_seed, S)
    exact = np.minimum.outer(np.arange(1, K + 1), np.arange(1, K + 1)) / S
    assert np.allclose(cov - np.diag(np.full(K, 0.5**2 + 0.1**2)), exact, atol=0.06 / S)
    assert np.allclose(np.sqrt(np.diag(cov)), draw_objectives.scatter_sigma([t], per_seed, S))
    # A twin's data are DEM members too: their standard errors correlate as the members' numbers do.
    twin = dataclasses.replace(t, correlated=True)
    ctwin = draw_objectives.scatter_covariance([twin], per_seed, S)
    corr = exact / np.sqrt(np.outer(np.diag(exact), np.diag(exact)))
    assert np.allclose(ctwin - exact - np.diag(np.full(K, 0.1**2)), corr * 0.5**2, atol=0.01)
    # The correlation pooled over more points, the variances of the points given.
    few = per_seed[:, :3] * np.array([1.0, 2.0, 3.0, 4.0])
    mixed = draw_objectives.scatter_covariance([t], few, 3, pooled=per_seed) - np.diag(np.full(K, 0.5**2 + 0.1**2))
    own = draw_objectives.seed_covariance(few) / 3
    assert np.allclose(np.diag(mixed), np.diag(own))
    assert np.allclose(draw_objectives.correlation(mixed), corr, atol=0.03)
    assert not np.allclose(draw_objectives.correlation(own), corr, atol=0.03)
    # A failed member (NaN) leaves its seed out of the pairs it spoils, and nothing else.
    spoiled = per_seed.copy()
    spoiled[0, 0, 2] = np.nan
    c2 = draw_objectives.scatter_covariance([t], spoiled, S)
    assert np.all(np.isfinite(c2)) and np.allclose(c2, cov, atol=0.1 / S)


def test_the_fit_covariance_is_the_spread_of_least_squares_under_correlated_errors():
    # A linear least squares r = J u - e with errors e ~ N(0, noise): the estimate's spread is the
    # sandwich H^-1 J^T noise J H^-1; (J^T J)^-1 alone, right for independent errors, is too small here.
    rng = np.random.default_rng(11)
    K = 8
    J = np.column_stack([np.arange(1, K + 1) / K, np.ones(K)])
    walk = np.minimum.outer(np.arange(1, K + 1), np.arange(1, K + 1)).astype(float)  # accumulated numbers
    noise = walk / np.sqrt(np.outer(np.diag(walk), np.diag(walk)))  # their correlation: each weight 1 / sigma
    e = rng.multivariate_normal(np.zeros(K), noise, size=40000)
    u = np.linalg.lstsq(J, e.T, rcond=None)[0].T
    spread = np.cov(u.T)
    cov = draw_fit._covariance(J, noise, chi2=0.0)
    assert np.allclose(cov, spread, rtol=0.03, atol=1e-3 * np.abs(spread).max())
    independent = draw_fit._covariance(J, np.eye(K), chi2=0.0)
    assert np.allclose(independent, np.linalg.inv(J.T @ J))
    assert independent[1, 1] < 0.7 * spread[1, 1]  # the level: every error shares the early draws' part
    # A misfit the errors do not explain widens it by chi^2 over its expectation (K - n when independent).
    assert np.allclose(draw_fit._covariance(J, np.eye(K), chi2=3.0 * (K - 2)), 3.0 * independent)
    assert np.allclose(draw_fit._covariance(J, np.eye(K), chi2=0.5 * (K - 2)), independent)


def test_user_csv_targets_and_bad_files(tmp_path):
    s = tiny_setup()
    f = tmp_path / "mine.csv"
    f.write_text("mass [kg],height [cm]\n1,2\n2,4.5\n3,6\n")
    (t,) = draw_objectives.csv_targets(f, s)
    assert t.kind == "height" and np.allclose(t.x, [1, 2, 3]) and np.allclose(t.value, [0.02, 0.045, 0.06])
    f.write_text("x [cm],height [cm]\n0,10\n2,5\n")
    (b,) = draw_objectives.csv_targets(f, s)
    assert b.kind == "boundary" and b.column_height == pytest.approx(0.10) and np.allclose(b.value, [0, 0.02])
    for text, words in (("mass [kg],height [cm]\n1,2\n0.5,3\n", "falls"),
                        ("mass [kg],height\n1,2\n2,3\n", "unit"),
                        ("mass [kg],height [cm]\n1,x\n2,3\n", "not a number"),
                        ("x [cm],y [cm]\n-1,10\n1,5\n", "negative")):
        f.write_text(text)
        with pytest.raises(DataFileError, match=words):
            draw_objectives.csv_targets(f, s)


def test_gradient_method_says_why_not():
    with pytest.raises(CalibrationInputError, match="gradient_horizon"):
        draw_calibration.calibrate(tiny_setup(), ["friction"], "paper", "/nonexistent", method="gradient")


# --------------------------------------------------------------------------
# The barrier's sag as a target


def test_barrier_sag_targets_read_draws_csv_and_pick_each_draw(tmp_path):
    o = dataclasses.replace(_obs([0, 2, 4, 6], [0, 0.1, 0.2, 0.3]), barrier_sag=np.array([0.01, 0.02, 0.04]))
    sag = draw_objectives.Target("barrier_sag", [1, 3, 4], [0, 0, 0], [0, 0, 0], 1e-4)
    assert np.allclose(draw_objectives.member_vector(sag, o), [0.01, 0.04, np.nan], equal_nan=True)
    # A member's sag comes from its draws.csv, by column name; an older file without it gives NaN.
    (tmp_path / "draws.csv").write_text("draw,accumulated_mass,barrier_sag\n1,2.0,0.005\n2,4.0,0.0125\n")
    assert np.allclose(draw_objectives._draws_column(tmp_path, "barrier_sag", 2), [0.005, 0.0125])
    assert np.all(np.isnan(draw_objectives._draws_column(tmp_path, "cavity_area", 2)))
    (tmp_path / "draws.csv").write_text("draw,barrier_sag\n1,x\n")
    with pytest.raises(CalibrationInputError, match="line 2: barrier_sag"):
        draw_objectives._draws_column(tmp_path, "barrier_sag", 1)


def test_twin_targets_by_kind_with_the_standard_error_of_the_seed_mean():
    s = tiny_setup()
    a = dataclasses.replace(_obs([0, 2, 4], [0, 0.1, 0.2]), barrier_sag=np.array([0.01, 0.03]))
    b = dataclasses.replace(_obs([0, 3, 5], [0, 0.1, 0.3]), barrier_sag=np.array([0.02, 0.05]))
    (sag,) = draw_objectives.twin_targets([a, b], s, kinds=("barrier_sag",))
    assert sag.kind == "barrier_sag" and np.array_equal(sag.x, [1, 2])
    assert np.allclose(sag.value, [0.015, 0.04]) and np.allclose(sag.sigma, [0.005, 0.01])  # sd / sqrt(2)
    assert sag.floor == pytest.approx(s.ore_radius * draw_objectives.SAG_FLOOR_RADII)
    assert draw_objectives.twin_kinds(["bond_modulus"]) == ("barrier_sag",)
    assert draw_objectives.twin_kinds(["friction", "bond_modulus"]) == ("height", "draw_mass", "barrier_sag")
    with pytest.raises(CalibrationInputError, match="compares height, draw_mass, barrier_sag"):
        draw_objectives.twin_targets([a, b], s, kinds=("boundary",))


# --------------------------------------------------------------------------
# The twin experiment on a tiny draw whose column reaches the barrier


# Measured (docs/calibrate_draw.md): in this 10 cm deep tiny draw the column
# reaches the barrier in the third 0.3 s draw, and its sag after draws 3-5
# falls from 7.5 to 4.6 to 3.6 cm as the bond modulus goes 1e3 -> 1e4 -> 1e5 Pa,
# against a scatter between seeds of ~1.1 cm; the column height and the mass
# drawn do not move beyond their scatter. A step of half a decade (a factor
# 3.2) moves every seed's sag the same way: the CRN difference is the modulus's
# effect, not chaos.
NAME, TRUTH, START, BOUNDS, STEP = "bond_modulus", 1e4, 1e3, (1e2, 1e6), 0.125  # 0.125 x 4 decades


def sag_setup():
    """The tiny draw made shallow (10 cm of ore over 5 cm ridges) with five 0.3 s draws."""
    outline = dataclasses.replace(tiny_setup().outline, ore_height=0.10, ridge_height=0.05)
    return tiny_setup(outline=outline, max_draws=5, draw_interval=0.3, generation_top=0.12, generation_bottom=0.05)


def test_the_benchmarks_setups_are_what_they_say():
    path = Path(__file__).parent.parent / "benchmarks" / "shallow_tiny.json"
    quick = scenes.quick_setup()
    assert draw_calibration.setup_from_json(path, quick) == sag_setup().replace(bond_modulus=quick.bond_modulus)
    # the two-parameter quick twin's: every member runs all its draws (a jammed draw does not end it)
    every = Path(__file__).parent.parent / "benchmarks" / "quick_every_draw.json"
    assert draw_calibration.setup_from_json(every, quick) == quick.replace(min_draw_mass=0.0)


@pytest.fixture(scope="module")
def twin_folder(tmp_path_factory):
    """The twin's setup file (the tiny draw made shallow) and the folder its fits write to."""
    folder = tmp_path_factory.mktemp("calibrate_draw")
    setup = folder / "tiny.json"
    s = sag_setup()
    o = s.outline
    setup.write_text(json.dumps({k: getattr(s, k) for k in (
        "generation_top", "generation_bottom", "relax_steps", "settle_time_max", "draw_interval", "max_draws",
        "min_draw_mass", "fill_mass", "layer_spacing")} | {"name": "tiny", "outline": {
        k: getattr(o, k) for k in ("width", "n_drawpoints", "drawpoint_spacing", "drawpoint_half_width",
                                   "ridge_height", "wall_height", "ore_height")}}))
    assert draw_calibration.setup_from_json(setup, scenes.quick_setup()) == s.replace(bond_modulus=
                                                                                     scenes.quick_setup().bond_modulus)
    return folder / "fit", setup, s


@pytest.fixture(scope="module")
def identified(twin_folder):
    """Whether these data can lead a local fit from the start to the truth, and pin it there: chi^2
    against the twin's data, with the fit's own seeds, at the start, at the fit's first step (10^0.5
    up) and at the truth (a sweep of those three points, weighted as the sweep weights). It must fall
    from the start to the step and to the truth, and be at least 1 lower at the truth than at the step,
    so that the data tell the truth from half a decade away at one standard error (what the recovery
    test asks of the fit's stated uncertainty). Chaos differs between processors and between builds of
    the arithmetic: the seeds' packings and their draws are another sample, and a sample can fail any
    of the three. Measured on an AMD EPYC: 2026-12-24, chi^2 8.4 at the start against 14.9 at the
    truth, where the Xeon these tests were made on separated them; 2026-12-25, with the compiled pair
    sums reordered and the pair search compiled, 11.1 at the start, 15.2 at the first step and 7.0 at
    the truth (the fit went down, to 800), and once the search's distance test rounded as jax.numpy's
    does, 8.5, 7.1 and 7.2 (the fit came to within half a decade, its stated uncertainty a factor 78).
    Run first, so that the fit after it knows how far it need go (twin_run); its members at the start
    are the fit's."""
    out, _, s = twin_folder
    fit, _ = draw_calibration.calibrate(s, [NAME], f"twin:{NAME}={TRUTH:g}", out, method="sweep", points=3,
                                        bounds={NAME: (START, TRUTH)}, workers=1)
    at_start, at_step, at_truth = fit.grid["chi2"]
    leads = at_truth < at_start and at_step < at_start and at_truth <= at_step - 1
    return leads, f"chi^2 {at_start:.3g} at the start, {at_step:.3g} at the first step, {at_truth:.3g} at the truth"


@pytest.fixture(scope="module")
def twin_run(twin_folder, identified):
    """`calibrate draw` end to end: the bond modulus from 1e3 towards its truth 1e4, from the barrier's sag:
    three iterations where these seeds can tell the truth from the start (the recovery tests), else one,
    all that the tests of its outputs need. Returns (exit code, folder, setup, iterations)."""
    from calibration import cli

    out, setup, s = twin_folder
    iterations = 3 if identified[0] else 1
    # one iteration, for the outputs alone: without the response surface's point (two members fewer)
    code = cli.main(["draw", "--scene", "quick", "--setup", str(setup), "--fit", NAME,
                     "--against", f"twin:{NAME}={TRUTH:g}", "--start", f"{NAME}={START:g}",
                     "--bounds", f"{NAME}={BOUNDS[0]:g}:{BOUNDS[1]:g}", "--step", str(STEP),
                     "--iterations", str(iterations), "--workers", "1", "--out", str(out), "--json"]
                    + ([] if iterations == 3 else ["--no-surface"]))
    return code, out, s, iterations


def _identified(identified):
    better, numbers = identified
    if not better:
        pytest.skip(f"these seeds' draws do not lead from the start to the truth and pin it on this processor "
                    f"({numbers})")


def test_twin_fit_recovers_the_modulus_within_its_stated_uncertainty(twin_run, identified):
    _identified(identified)
    code, out, _, _ = twin_run
    assert code in (0, 4)
    fit = strict_json((out / "fit.json").read_text())
    for key in ("params", "stderr", "correlation", "iterations", "simulations", "wall_seconds", "method", "workers"):
        assert key in fit
    value, se = fit["params"][NAME], fit["stderr_log10"][NAME]
    miss = abs(math.log10(value / TRUTH))
    assert miss < abs(math.log10(START / TRUTH)) / 2  # from a factor 10 away to within a factor 3.2
    assert 0 < se < 0.5 and miss <= 2 * se  # informative, and it covers the truth
    assert fit["stderr"][NAME] == pytest.approx(value * math.log(10) * se)
    assert fit["method"] == "lm" and fit["simulations"] >= 4 and fit["workers"] >= 1


def test_twin_outputs_read_back(twin_run):
    _, out, _, _ = twin_run
    fit = strict_json((out / "fit.json").read_text())
    rows = (out / "history.csv").read_text().splitlines()
    assert rows[0].startswith(f"evaluation,role,seed,{NAME},status")
    assert len(rows) - 1 >= fit["simulations"]
    assert {"centre", f"step:{NAME}"} <= {r.split(",")[1] for r in rows[1:]}
    report = (out / "report.md").read_text()
    assert "Hang-up clearing pulled out" in report and NAME in report and "twin barrier_sag" in report
    assert f"a factor {10 ** fit['stderr_log10'][NAME]:.4g}" in report
    assert 0.0 <= fit["hangup_share"] <= 1.0
    # The misfit before and after, from the numbers the report lists beside the reference.
    rows = [line.split("|")[1:-1] for line in report.splitlines() if line.startswith("| twin barrier_sag |") and line.count("|") == 7]
    ref, start, fitted = (np.array([float(r[k]) for r in rows]) for k in (2, 3, 4))
    (m,) = fit["misfit"]
    assert m["kind"] == "barrier_sag" and len(rows) == 5
    assert m["start"] == pytest.approx(np.sqrt(np.mean((start - ref) ** 2)), rel=2e-3)
    assert m["fitted"] == pytest.approx(np.sqrt(np.mean((fitted - ref) ** 2)), rel=2e-3)
    assert f"| {m['target']} | sag [m] |" in report
    assert (out / "fit.png").stat().st_size > 0 and (out / "surface.png").stat().st_size > 0


def _kwargs(iterations):
    """twin_run's fit, as library arguments."""
    return dict(start={NAME: START}, bounds={NAME: BOUNDS}, step=STEP, iterations=iterations, workers=1,
                surface=iterations == 3)


def test_a_second_call_reruns_nothing_and_a_foreign_folder_is_refused(twin_run, tmp_path):
    from calibration import cli

    _, out, s, iterations = twin_run
    problem_members = out / draw_calibration.MEMBERS
    before = sorted(p.name for p in problem_members.iterdir())
    fit, _ = draw_calibration.calibrate(s, [NAME], f"twin:{NAME}={TRUTH:g}", out, **_kwargs(iterations))
    assert sorted(p.name for p in problem_members.iterdir()) == before  # every member was cached
    assert fit.params[NAME] == strict_json((out / "fit.json").read_text())["params"][NAME]
    (tmp_path / "notes.txt").write_text("mine")
    assert cli.main(["draw", "--fit", "friction", "--against", "paper", "--out", str(tmp_path)]) == 2


def test_sweep_on_the_same_members(twin_run, identified):
    _identified(identified)
    _, out, s, _ = twin_run
    problem_members = out / draw_calibration.MEMBERS
    before = sorted(p.name for p in problem_members.iterdir())
    # The grid's two points are the LM's start and its first step: cached, and counted.
    nearer = START * 10 ** (STEP * 4)
    fit, problem = draw_calibration.calibrate(s, [NAME], f"twin:{NAME}={TRUTH:g}", out, method="sweep", points=2,
                                              bounds={NAME: (START, nearer)}, workers=1)
    assert sorted(p.name for p in problem_members.iterdir()) == before
    assert fit.method == "sweep" and fit.simulations == 4
    assert fit.params[NAME] == pytest.approx(nearer)  # the point nearer the truth wins
    chi2 = np.asarray(fit.grid["chi2"])
    assert chi2.shape == (2,) and fit.chi2 == pytest.approx(chi2.min())


def test_cli_errors_name_the_problem(tmp_path, capsys):
    from calibration import cli

    for argv, words in (
            (["--fit", "rolling_resistence", "--against", "paper"], "did you mean"),
            (["--fit", "bond_modulus", "--bounds", "bond_modulus=5:1", "--against", "paper"], "low < high"),
            (["--fit", "friction", "--against", "twin:friction"], "NAME=VALUE"),
            (["--fit", "bond_modulus", "--against", "twin:bond_modulus=1e7", "--targets", "boundary"],
             "a twin experiment compares height, draw_mass, barrier_sag"),
            (["--fit", "friction", "--against", str(tmp_path / "none.csv")], "none.csv"),
            (["--fit", "friction", "--against", "paper", "--method", "gradient"], "gradient_horizon")):
        assert cli.main(["draw", *argv, "--out", str(tmp_path / "o")]) == 2
        assert words in capsys.readouterr().err


def test_members_run_every_draw_unless_told_otherwise():
    every = draw_calibration.EVERY_DRAW
    assert every == 0.0
    assert draw_calibration.member_changes() == {"min_draw_mass": 0.0}
    assert draw_calibration.member_changes(np.int64(3), None) == {"max_draws": 3}
    assert draw_calibration.member_changes(2, 1.5) == {"max_draws": 2, "min_draw_mass": 1.5}
    for bad, words in (((0, every), "max_draws"), ((2.5, every), "max_draws"), ((True, every), "max_draws"),
                       ((None, -1.0), "0 kg or more"), ((None, math.nan), "0 kg or more"), ((None, "1"), "0 kg")):
        with pytest.raises(CalibrationInputError, match=words):
            draw_calibration.member_changes(*bad)
    # Every member of a fit takes the changes: a member of quick ends after no draw by flow.
    quick = scenes.quick_setup()
    assert quick.min_draw_mass > 0 and quick.replace(**draw_calibration.member_changes()).min_draw_mass == 0.0


def test_cli_passes_the_end_rule_a_user_chose(tmp_path, capsys, monkeypatch):
    """--min-draw-mass reaches calibrate(); a --setup file's min_draw_mass is kept (None); both refused."""
    from calibration import cli

    seen = []

    def fake(scene, fit, against, out, **kwargs):
        seen.append((scene.min_draw_mass, kwargs["min_draw_mass"]))
        raise CalibrationInputError("stand-in")

    monkeypatch.setattr(draw_calibration, "calibrate", fake)
    setup = tmp_path / "setup.json"
    setup.write_text(json.dumps({"min_draw_mass": 2.0}))
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"max_draws": 3}))
    base = ["draw", "--fit", "friction", "--against", "paper", "--out", str(tmp_path / "o")]
    quick = scenes.quick_setup().min_draw_mass
    for extra, expected in (([], (quick, 0.0)), (["--min-draw-mass", "0.5"], (quick, 0.5)),
                            (["--setup", str(setup)], (2.0, None)), (["--setup", str(other)], (quick, 0.0))):
        assert cli.main(base + extra) == 2 and "stand-in" in capsys.readouterr().err
        assert seen.pop() == expected
    assert cli.main(base + ["--setup", str(setup), "--min-draw-mass", "1"]) == 2
    assert "give it in one place" in capsys.readouterr().err and not seen
    assert cli.main(base + ["--min-draw-mass", "-1"]) == 2
    assert "--min-draw-mass must be a number >= 0" in capsys.readouterr().err and not seen


def test_a_relative_boundary_is_reported_over_the_model_s_height():
    from calibration import draw_report

    relative, boundary = draw_objectives.paper_targets(scenes.quick_setup(), ("relative_height", "boundary"))
    assert draw_report.units(boundary) == ("height / H", "half-width / H")
    assert draw_report.units(relative) == ("m / M_top", "h / H")


# --------------------------------------------------------------------------
# The LM's finite differences, on a stand-in for the members (no DEM run)

def _saturating_problem(tmp_path, monkeypatch):
    """A one-parameter problem whose members are a closed form: four numbers that fall with log10 of
    the bond modulus and flatten above ~3e7 Pa (as the sag does once the barrier bridges the column),
    plus a seed's +-2 % that cancels in the mean of seeds 0 and 1. Returns (problem, the points asked)."""
    params = draw_params.parameters(["bond_modulus"], scenes.quick_setup(), {"bond_modulus": (1e5, 1e9)})
    scale = np.array([10.0, 20.0, 30.0, 40.0])

    def numbers(modulus, seed):
        clean = scale * (1 - np.tanh(2 * (math.log10(modulus) - 7.5)))
        return clean * (1 + 0.02 * (-1) ** seed)

    truth = 2e7
    target = draw_objectives.Target("barrier_sag", np.arange(1, 5), numbers(truth, 0) / 1.02,
                                    np.zeros(4), 0.0, label="stand-in")
    problem = draw_fit.Problem(scenes.quick_setup(), tuple(params), (target,), (0, 1), tmp_path)
    asked = []

    def run(self, points):
        asked.append([role for role, _ in points])
        out = np.array([[numbers(self.values(u)["bond_modulus"], s) for s in problem.seeds] for _, u in points])
        self.keys.update((tuple(np.round(u, 12)), s) for _, u in points for s in problem.seeds)
        self.evaluations += 1
        return out

    monkeypatch.setattr(draw_fit.Evaluator, "run", run)
    return problem, truth, asked


def test_central_differences_ask_both_sides_and_say_so(tmp_path, monkeypatch):
    problem, truth, asked = _saturating_problem(tmp_path, monkeypatch)
    fit = draw_fit.fit_lm(problem, {"bond_modulus": 2e8}, step=0.1, max_iterations=30, central=True)
    # the centre of every step tried; both sides of it only where the step was taken
    assert asked[0] == ["centre"] and asked[1] == ["step+:bond_modulus", "step-:bond_modulus"]
    assert all(roles in (["centre"], ["step+:bond_modulus", "step-:bond_modulus"]) for roles in asked)
    assert fit.derivative.startswith("central finite differences of 0.1")
    assert fit.record()["derivative"] == fit.derivative
    assert abs(math.log10(fit.params["bond_modulus"] / truth)) < 0.02
    before = len(asked)
    forward = draw_fit.fit_lm(problem, {"bond_modulus": 2e8}, step=0.1, max_iterations=30)
    assert len(asked) > before and all(roles in (["centre"], ["step:bond_modulus"]) for roles in asked[before:])
    assert forward.derivative.startswith("forward finite differences of 0.1")
    # the case central differences are for: from the flat side, the forward secant sees no slope
    assert abs(math.log10(forward.params["bond_modulus"] / truth)) > 0.5


def test_a_rejected_step_costs_the_seeds_members_alone(tmp_path, monkeypatch):
    """The LM asks for the Jacobian's members (one step per parameter and seed) only where it takes a
    step: a step it rejects runs its centre's seeds only, and the simulations count just those."""
    problem, truth, asked = _saturating_problem(tmp_path, monkeypatch)
    fit = draw_fit.fit_lm(problem, {"bond_modulus": 2e6}, step=0.1, max_iterations=30)
    centres = sum(roles == ["centre"] for roles in asked)
    jacobians = sum(roles == ["step:bond_modulus"] for roles in asked)
    assert centres + jacobians == len(asked) and asked[:2] == [["centre"], ["step:bond_modulus"]]
    assert 1 <= jacobians < centres  # some steps were rejected, and ran no steps of their own
    assert centres == fit.iterations + 1  # the start and every step tried
    S = len(problem.seeds)
    assert fit.simulations == S * (centres + jacobians) < 2 * S * centres  # the old cost: (1 + n) S each
    assert abs(math.log10(fit.params["bond_modulus"] / truth)) < 0.02
    # A curved response without chaos: no plane fits its points, and the answer is the LM's own.
    assert not fit.surface["used"] and "not a plane" in fit.surface["why"]
    assert fit.surface["lack_of_fit"] > fit.surface["limit"] > 1
    assert fit.params == fit.lm_params and fit.record()["surface"] == fit.surface


def test_a_mean_over_fewer_seeds_is_weighed_by_its_larger_scatter():
    """A member that stopped early leaves its point's mean to the other seeds: that number's sigma
    grows to sqrt(sigma^2 + s^2 (1/S' - 1/S)), so a point resting on one seed's chaos does not look
    like a better fit than one all S seeds agree on."""
    sigma, seed_var = np.array([1.0, 2.0]), np.array([4.0, 16.0])  # S = 4: s^2 / 4 = 1 and 4 of sigma^2
    per_seed = np.array([[[1.0, 2.0], [np.nan, 3.0], [np.nan, 1.0], [np.nan, 2.0]]])  # [P=1, S=4, K=2]
    np.testing.assert_allclose(draw_fit._sigma_given(sigma, seed_var, per_seed[0]),
                               [math.sqrt(1 + 4 * (1 - 1 / 4)), 2.0])
    chi2 = draw_fit._chi2(per_seed, np.zeros(2), sigma, seed_var)
    assert chi2[0] == pytest.approx(1.0 / 4.0 + 1.0)  # (1 / 2)^2 + (2 / 2)^2
    assert draw_fit._chi2(per_seed, np.zeros(2), sigma)[0] == pytest.approx(1.0 + 1.0)  # weighed as four seeds
    assert draw_fit._chi2(np.full((1, 4, 2), np.nan), np.zeros(2), sigma, seed_var)[0] == np.inf


def test_a_plane_through_the_points_is_found_and_refused_where_it_cannot_be():
    rng = np.random.default_rng(3)
    points = rng.uniform(-1, 1, (12, 2))
    slope = np.array([[1.0, -2.0], [0.5, 3.0], [2.0, 0.0]])
    means = 5.0 + points @ slope.T
    rs = draw_fit.response_surface(points, means, np.ones(3), np.zeros(2), np.ones(2))
    assert rs["why"] is None and rs["lack_of_fit"] < 1e-20
    np.testing.assert_allclose(rs["intercept"], 5.0)
    np.testing.assert_allclose(rs["slope"], slope, atol=1e-12)
    ref = means[4]
    np.testing.assert_allclose(draw_fit.surface_point(rs["intercept"], rs["slope"], ref, np.ones(3), np.zeros(2),
                                                      -np.ones(2), np.ones(2)), points[4], atol=1e-12)
    # the least squares lands outside the bounds: onto them
    far = draw_fit.surface_point(rs["intercept"], rs["slope"], 5.0 + slope @ [3.0, 0.0], np.ones(3), np.zeros(2),
                                 -np.ones(2), np.ones(2))
    assert far[0] == 1.0
    line = np.column_stack([points[:, 0], 2 * points[:, 0]])
    assert "on a line" in draw_fit.response_surface(line, means, np.ones(3), np.zeros(2), np.ones(2))["why"]
    assert "too few" in draw_fit.response_surface(points[:3], means[:3], np.ones(3), np.zeros(2), np.ones(2))["why"]
    missing = means.copy()
    missing[:9, 0] = np.nan  # left out: 3 points remain
    assert "3 points" in draw_fit.response_surface(points, missing, np.ones(3), np.zeros(2), np.ones(2))["why"]
    curved = means + 4.0 * points[:, :1] ** 2
    bent = draw_fit.response_surface(points, curved, np.full(3, 0.1), np.zeros(2), np.ones(2), noise_dof=30)
    assert bent["lack_of_fit"] > bent["limit"] > 1 and "not a plane" in bent["why"]
    # the same residuals over a noise as large as they are: a plane, within its noise
    noisy = draw_fit.response_surface(points, curved, np.full(3, 2.0), np.zeros(2), np.ones(2), noise_dof=30)
    assert noisy["why"] is None and noisy["lack_of_fit"] < noisy["limit"]


def _chaotic_problem(tmp_path, monkeypatch, salt, surface_offset=0.0):
    """A one-parameter stand-in with chaos: four numbers rising linearly with log10 of the modulus,
    each member's own noise (sd 0.6) drawn anew at every point and seed, as a chaotic draw's differs
    between parameter points beyond its chaos floor. The reference is the truth's clean numbers.
    surface_offset: added to the members of the response surface's point (a plane that misses)."""
    params = draw_params.parameters(["bond_modulus"], scenes.quick_setup(), {"bond_modulus": (1e5, 1e9)})
    slope = np.array([1.0, 2.0, 3.0, 4.0])

    def numbers(modulus, seed):
        x = math.log10(modulus)
        noise = np.random.default_rng([salt, seed, int(round(x * 1e9))]).normal(0.0, 0.6, slope.size)
        return slope * x + noise

    truth = 2e7
    target = draw_objectives.Target("draw_mass", np.arange(1, slope.size + 1), slope * math.log10(truth),
                                    np.zeros(slope.size), 0.0)
    problem = draw_fit.Problem(scenes.quick_setup(), tuple(params), (target,), (0, 1, 2, 3), tmp_path)
    roles = []

    def run(self, points):
        roles.extend(role for role, _ in points)
        self.keys.update((tuple(np.round(u, 12)), s) for _, u in points for s in problem.seeds)
        return np.array([[numbers(self.values(u)["bond_modulus"], s) + (surface_offset if role == "surface" else 0.0)
                          for s in problem.seeds] for role, u in points])

    monkeypatch.setattr(draw_fit.Evaluator, "run", run)
    return problem, truth, roles


def test_the_response_surface_averages_the_chaos_that_picks_the_lm_s_best_point(tmp_path, monkeypatch):
    """Over realisations of the members' chaos, the plane through every point a fit ran lies nearer
    the truth than the LM's best point (the one whose noise happened to favour it), for the S members
    of its own point; its stated error is the plane's slope's."""
    surface, best, used = [], [], 0
    for salt in range(8):
        problem, truth, roles = _chaotic_problem(tmp_path, monkeypatch, salt)
        fit = draw_fit.fit_lm(problem, {"bond_modulus": 1e6}, step=0.1, max_iterations=8)
        assert fit.surface["lack_of_fit"] < fit.surface["limit"]  # a plane, within the chaos
        assert roles.count("surface") == 1 and roles[-1] == "surface"
        assert fit.simulations == len(problem.seeds) * len(roles)
        assert fit.record()["lm_params"] == fit.lm_params and fit.record()["surface"] == fit.surface
        assert 0 < fit.stderr_log10["bond_modulus"] < 0.2
        if fit.surface["used"]:
            used += 1
            assert fit.surface["why"] is None and fit.params == fit.surface["params"] != fit.lm_params
            assert fit.chi2 == fit.surface["chi2"]
        else:  # its own members happened to fit worse: the LM's point stands
            assert "fit the data worse" in fit.surface["why"] and fit.params == fit.lm_params
        surface.append(math.log10(fit.params["bond_modulus"] / truth))
        best.append(math.log10(fit.lm_params["bond_modulus"] / truth))
    rms = lambda e: math.sqrt(np.mean(np.square(e)))  # noqa: E731
    assert used >= 6 and rms(surface) < 0.8 * rms(best)
    off, _, roles = _chaotic_problem(tmp_path, monkeypatch, 0)
    plain = draw_fit.fit_lm(off, {"bond_modulus": 1e6}, step=0.1, max_iterations=8, surface=False)
    assert "surface" not in roles and plain.params == plain.lm_params and plain.surface is None
    # A plane whose point's own members fit worse than the LM's best point's (by more than
    # 2 sqrt(2 dof) in chi^2): its members ran and are counted, and the answer is the LM's.
    missed, _, roles = _chaotic_problem(tmp_path, monkeypatch, 0, surface_offset=3.0)
    fit = draw_fit.fit_lm(missed, {"bond_modulus": 1e6}, step=0.1, max_iterations=8)
    assert roles[-1] == "surface" and fit.simulations == len(missed.seeds) * len(roles)
    assert not fit.surface["used"] and "fit the data worse" in fit.surface["why"]
    assert fit.surface["chi2"] > fit.chi2 + 2 * math.sqrt(2 * fit.dof) and fit.params == fit.lm_params
    assert fit.params == plain.params and fit.stderr == plain.stderr  # the LM's answer and its secant's error


def test_central_differences_are_cut_at_the_bounds(tmp_path, monkeypatch):
    problem, truth, asked = _saturating_problem(tmp_path, monkeypatch)
    seen = []
    original = draw_fit.Evaluator.run

    def spy(self, points):
        seen.append([self.values(u)["bond_modulus"] for _, u in points])
        return original(self, points)

    monkeypatch.setattr(draw_fit.Evaluator, "run", spy)
    draw_fit.fit_lm(problem, {"bond_modulus": 1e9}, step=0.1, max_iterations=1, central=True)
    (centre,), (plus, minus) = seen[:2]  # the start, then its Jacobian's two sides
    assert centre == pytest.approx(1e9) and plus == pytest.approx(1e9)  # no step past the upper bound
    assert minus == pytest.approx(10 ** 8.6)  # 0.1 of the 4 decades below


def test_the_stated_error_counts_the_correlation_between_draws(tmp_path, monkeypatch):
    # A stand-in whose numbers after draws 1-4 rise with log10 of the modulus, and whose seeds
    # differ by offsets accumulated from draw to draw (as the mass drawn does), their mean zero.
    params = draw_params.parameters(["bond_modulus"], scenes.quick_setup(), {"bond_modulus": (1e5, 1e9)})
    slope = np.array([1.0, 2.0, 3.0, 4.0])
    offsets = np.cumsum([[0.3, 0.2, -0.1, 0.2], [-0.3, -0.2, 0.1, -0.2],
                         [0.1, 0.3, 0.2, -0.1], [-0.1, -0.3, -0.2, 0.1]], axis=1)  # seeds 0-3

    def numbers(modulus, seed):
        return slope * math.log10(modulus) + offsets[seed]

    truth = 2e7
    target = draw_objectives.Target("draw_mass", np.arange(1, 5), slope * math.log10(truth), np.zeros(4), 0.0)
    problem = draw_fit.Problem(scenes.quick_setup(), tuple(params), (target,), (0, 1, 2, 3), tmp_path)

    def run(self, points):
        self.keys.update((tuple(np.round(u, 12)), s) for _, u in points for s in problem.seeds)
        return np.array([[numbers(self.values(u)["bond_modulus"], s) for s in problem.seeds] for _, u in points])

    monkeypatch.setattr(draw_fit.Evaluator, "run", run)
    fit = draw_fit.fit_lm(problem, {"bond_modulus": 1e6}, step=0.1, max_iterations=30)
    assert fit.params["bond_modulus"] == pytest.approx(truth, rel=1e-6)
    # By hand: the seeds' covariance C, sigma^2 = diag(C) / 4, and the sandwich of the one parameter.
    C = offsets.T @ offsets / 3
    sigma = np.sqrt(np.diag(C) / 4)
    j = slope / sigma
    sandwich = math.sqrt(j @ (C / 4 / np.outer(sigma, sigma)) @ j) / (j @ j)
    assert fit.stderr_log10["bond_modulus"] == pytest.approx(sandwich, rel=1e-6)
    assert fit.stderr_log10["bond_modulus"] > 1.5 / math.sqrt(j @ j)  # what independent draws would state


def test_twin_data_seeds_default_to_the_fit_s_plus_the_offset_or_are_given(tmp_path, monkeypatch):
    asked = []

    class Stop(Exception):
        pass

    def run_ensemble(members, out, **runner):
        asked.append(sorted(m.seed for m in members))
        raise Stop

    monkeypatch.setattr(draw_calibration.ensemble, "run_ensemble", run_ensemble)
    args = (tiny_setup(), ["friction"], "twin:friction=0.4", tmp_path)
    for twin_seeds, expected in ((None, [1000, 1001]), ((2000, 2001, 2002), [2000, 2001, 2002])):
        with pytest.raises(Stop):
            draw_calibration.calibrate(*args, seeds=(0, 1), workers=1, twin_seeds=twin_seeds)
        assert asked[-1] == expected
    for bad in ((2000,), (1, 2000)):
        with pytest.raises(CalibrationInputError, match=r"two or more seeds of their own.*fit's \[0, 1\]"):
            draw_calibration.calibrate(*args, seeds=(0, 1), workers=1, twin_seeds=bad)
    with pytest.raises(CalibrationInputError, match="twin_seeds are the seeds of a twin's data"):
        draw_calibration.calibrate(tiny_setup(), ["friction"], "paper", tmp_path, workers=1, twin_seeds=(5, 6))
    assert len(asked) == 2
