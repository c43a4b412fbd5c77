"""The Levenberg-Marquardt solver: agreement with MINPACK and numpy, batching, failure values."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import calibration  # noqa: F401  (float64)
from calibration import castro, lm


def _line(params, data):
    x, y = data
    return params[0] + params[1] * x - y


_LINE = lm.CompiledSolve(lm.levenberg_marquardt(_line, ("intercept", "slope")))
_CASTRO_BATCH = lm.CompiledSolve(jax.vmap(
    lm.levenberg_marquardt(castro.residual, castro.PARAMETER_NAMES), in_axes=(0, 0, 0)))

TRUE_CASTRO = np.array([56.257, 233.588, 5.54e-2])
MASS = np.linspace(80.0, 1300.0, 15)


def _castro_data(seed, noise=0.8):
    rng = np.random.default_rng(seed)
    height = np.asarray(castro.column_height(TRUE_CASTRO, MASS))
    return MASS, height + rng.normal(0, noise, MASS.size)


def test_float64_is_on():
    assert jnp.asarray(1.0).dtype == jnp.float64


def test_linear_fit_matches_numpy_polyfit_with_covariance():
    rng = np.random.default_rng(3)
    x = np.linspace(0.0, 10.0, 12)
    y = 2.0 - 0.7 * x + rng.normal(0, 0.3, x.size)
    result = lm.fit(_LINE, np.array([0.0, 0.0]), (x, y), y)
    slope_intercept, cov_unscaled = np.polyfit(x, y, 1, cov="unscaled")
    residuals = np.polyval(slope_intercept, x) - y
    cov = cov_unscaled * (residuals @ residuals) / (x.size - 2)
    np.testing.assert_allclose(result.params, slope_intercept[::-1], rtol=1e-10)
    np.testing.assert_allclose(np.asarray(result.covariance)[::-1, ::-1], cov, rtol=1e-8)
    np.testing.assert_allclose(result.stderr, np.sqrt(np.diag(cov))[::-1], rtol=1e-8)
    np.testing.assert_allclose(np.diag(result.correlation_matrix), 1.0, rtol=1e-12)
    r2 = 1 - np.sum(residuals**2) / np.sum((y - y.mean())**2)
    assert float(result.r2) == pytest.approx(r2, rel=1e-12)
    assert float(result.correlation) == pytest.approx(np.sqrt(r2), rel=1e-10)
    assert bool(result.converged)
    assert float(result.wall_seconds) >= 0


def test_jax_lm_equals_minpack_on_noisy_castro_data():
    mass, height = _castro_data(seed=0)
    start = np.array([40.0, 150.0, 0.08])
    ours = castro.fit(mass, height, params0=start)
    minpack = castro.fit(mass, height, params0=start, solver="minpack")
    assert bool(ours.converged) and bool(minpack.converged)
    np.testing.assert_allclose(ours.params, minpack.params, rtol=1e-6)
    np.testing.assert_allclose(ours.stderr, minpack.stderr, rtol=1e-6)


def test_vmap_of_fits_equals_single_fits():
    """Three noisy datasets, each from its own start, solved as one batch."""
    datasets = [_castro_data(seed) for seed in (10, 11, 12)]
    starts = np.array([[40.0, 150.0, 0.08], [70.0, 300.0, 0.04], [56.0, 230.0, 0.055]])
    mass = np.stack([d[0] for d in datasets])
    height = np.stack([d[1] for d in datasets])
    batched = lm.fit(_CASTRO_BATCH, starts, (mass, height), height)
    assert batched.params.shape == (3, 3)
    for i, (m, h) in enumerate(datasets):
        single = castro.fit(m, h, params0=starts[i])
        # Batched and unbatched linear algebra round differently in the last
        # bits. LM's last steps are judged by cost reductions, which round-off
        # resolves only to ~eps * cost, so in eq. (4)'s flat h0-m_h valley a
        # solve pins the optimum to ~1e-9 relative (MINPACK does no better),
        # and the step at which it stops may differ by a few iterations.
        np.testing.assert_allclose(batched.params[i], single.params, rtol=1e-7)
        np.testing.assert_allclose(batched.stderr[i], single.stderr, rtol=1e-7)
        assert bool(batched.converged[i]) and bool(single.converged)
        assert abs(int(batched.iterations[i]) - int(single.iterations)) <= 5


def test_start_where_residuals_are_nan_is_reported_not_iterated():
    mass, height = _castro_data(seed=1)
    # A tiny negative m_h overflows exp(-m / m_h) to inf at the start.
    result = castro.fit(mass, height, params0=np.array([50.0, -1e-3, 0.05]))
    assert not bool(result.converged)
    assert int(result.status) == lm.STALLED
    assert int(result.iterations) == 0


def test_stationary_start_is_not_moved():
    """A start at the optimum meets gtol before any step: no evaluation is spent."""
    x = np.linspace(0.0, 10.0, 12)
    y = 2.0 - 0.7 * x + np.random.default_rng(3).normal(0, 0.3, x.size)
    slope, intercept = np.polyfit(x, y, 1)
    optimum = np.array([intercept, slope])
    result = lm.fit(_LINE, optimum, (x, y), y)
    assert int(result.status) == lm.CONVERGED_GRADIENT and int(result.iterations) == 0
    np.testing.assert_array_equal(result.params, optimum)


def _rise(params, data):
    x, y = data
    return params[0] * (1.0 - jnp.exp(-params[1] * x)) - y


_RISE_X = np.arange(1.0, 11.0)
_RISE_Y = 2.0 * (1.0 - np.exp(-0.5 * _RISE_X))
_RISE = jax.jit(lm.levenberg_marquardt(_rise, ("b1", "b2")))


@pytest.mark.parametrize("b2", [30.0, 1000.0])
def test_tolerance_met_on_a_plateau_is_stalled_not_converged(b2):
    """y = b1 (1 - exp(-b2 x)) from b2 far above its 0.5, where exp(-b2 x) ~ 0.

    From b2 = 30 b2's column is 1e-13 of b1's: every step that moves b2 by the
    radius in scaled units overflows, the radius collapses below xtol and
    neither parameter moves; the Gauss-Newton step from there is O(1) in
    scaled units, so this is no minimum. From b2 = 1000 the column underflows
    to exactly zero: b1 alone is fitted (to the mean of y) and the gradient
    test is met, but b2 has no influence, so this is no minimum either.
    Both are STALLED, never converged."""
    result = _RISE(jnp.array([1.0, b2]), (_RISE_X, _RISE_Y), _RISE_Y)
    assert int(result.status) == lm.STALLED and not bool(result.converged)
    assert float(result.params[1]) == b2
    assert float(result.ssr) > 1.0
    if b2 == 1000.0:
        assert float(result.params[0]) == pytest.approx(np.mean(_RISE_Y), rel=1e-8)


def test_the_plateau_model_is_solved_from_a_start_where_b2_acts():
    result = _RISE(jnp.array([1.0, 1.0]), (_RISE_X, _RISE_Y), _RISE_Y)
    assert bool(result.converged)
    np.testing.assert_allclose(result.params, [2.0, 0.5], rtol=1e-10)


def test_equilibrated_svd_is_the_svd_of_unit_columns():
    """J / norms = U diag(s) V^T with unit (non-zero) columns; a zero column is
    left unscaled (norm 1), and the covariance built from it is unchanged."""
    rng = np.random.default_rng(8)
    J = rng.normal(size=(7, 3)) * np.array([1e-3, 1.0, 1e4])
    J[:, 0] = 0.0
    norms, u, s, vt = lm.equilibrated_svd(jnp.asarray(J))
    np.testing.assert_allclose(norms, [1.0, np.linalg.norm(J[:, 1]), np.linalg.norm(J[:, 2])],
                               rtol=1e-14)
    np.testing.assert_allclose((u * s[None, :]) @ vt, J / np.asarray(norms)[None, :], atol=1e-14)
    np.testing.assert_allclose(s, np.linalg.svd(J / np.asarray(norms), compute_uv=False),
                               rtol=1e-12, atol=1e-14)
    r = rng.normal(size=7)
    args = (jnp.zeros(3), jnp.asarray(r), jnp.asarray(J), jnp.asarray(r))
    kwargs = dict(iterations=0, status=lm.CONVERGED_GRADIENT, names=())
    shared = lm.statistics_at(*args, **kwargs, svd=(norms, u, s, vt))
    own = lm.statistics_at(*args, **kwargs)
    np.testing.assert_array_equal(shared.covariance, own.covariance)


def test_iteration_cap_is_reported():
    solve = lm.levenberg_marquardt(castro.residual, castro.PARAMETER_NAMES,
                                   lm.LMConfig(max_iterations=1))
    mass, height = _castro_data(seed=2)
    result = jax.jit(solve)(jnp.array([20.0, 900.0, 0.2]), (mass, height), height)
    assert int(result.status) == lm.MAX_ITERATIONS
    assert not bool(result.converged)


def test_statuses_are_an_int_enum_with_messages():
    """The members keep the old integer values and names, carry their messages,
    and a solve's int32 status maps back to its member on the host."""
    values = {"RUNNING": 0, "CONVERGED_STEP": 1, "CONVERGED_COST": 2, "CONVERGED_GRADIENT": 3,
              "MAX_ITERATIONS": 4, "STALLED": 5}
    assert {s.name: int(s) for s in lm.Status} == values
    for name, value in values.items():
        assert getattr(lm, name) is lm.Status(value) == value
        assert lm.STATUS_NAMES[value] == lm.Status(value).message
    assert lm.Status.STALLED.message == "stalled (no step reduces the cost)"
    assert len({s.message for s in lm.Status}) == len(lm.Status)
    solve = lm.levenberg_marquardt(castro.residual, castro.PARAMETER_NAMES,
                                   lm.LMConfig(max_iterations=1))
    mass, height = _castro_data(seed=2)
    result = jax.jit(solve)(jnp.array([20.0, 900.0, 0.2]), (mass, height), height)
    assert result.status.dtype == jnp.int32
    assert lm.Status(int(result.status)) is lm.Status.MAX_ITERATIONS


def test_compiled_solve_compiles_once_per_shape():
    mass, height = _castro_data(seed=4)
    before = len(castro.SOLVE._compiled)
    castro.fit(mass, height)
    castro.fit(mass, height + 1.0)
    assert len(castro.SOLVE._compiled) <= before + 1


def test_too_few_points_and_nan_raise():
    with pytest.raises(lm.CalibrationInputError, match="at least 4"):
        castro.fit([100.0, 200.0, 300.0], [20.0, 35.0, 45.0])
    with pytest.raises(lm.CalibrationInputError, match="non-finite"):
        castro.fit([100.0, 200.0, 300.0, np.nan], [20.0, 35.0, 45.0, 50.0])
    with pytest.raises(ValueError):  # CalibrationInputError is a ValueError
        castro.fit([100.0, 200.0, 300.0, 400.0], [20.0, 35.0, 45.0])


def test_the_jacobian_is_evaluated_only_where_a_step_is_taken():
    """Each step tried costs one evaluation of the residuals; their Jacobian
    is asked for at the start and at the steps taken only (as MINPACK's
    lmder does): an ensemble's Jacobian costs n times its residuals' runs.
    Rosenbrock's valley from (-1.2, 1) rejects some of its steps."""
    def plain(p, data):
        return jnp.stack([10.0 * (p[1] - p[0] ** 2), 1.0 - p[0]])

    asked = {"residuals": [], "jacobian": []}

    def on_host(p, kind):
        p = np.asarray(p)
        asked[kind].append(tuple(p))
        r = np.array([10.0 * (p[1] - p[0] ** 2), 1.0 - p[0]])
        return r if kind == "residuals" else (r, np.array([[-20.0 * p[0], 10.0], [-1.0, 0.0]]))

    shapes = (jax.ShapeDtypeStruct((2,), jnp.float64), jax.ShapeDtypeStruct((2, 2), jnp.float64))

    @jax.custom_jvp
    def counted(p):
        return jax.pure_callback(lambda x: on_host(x, "residuals"), shapes[0], p)

    @counted.defjvp
    def _(primals, tangents):
        r, J = jax.pure_callback(lambda x: on_host(x, "jacobian"), shapes, primals[0])
        return r, J @ tangents[0]

    start = np.array([-1.2, 1.0])
    reference = lm.levenberg_marquardt(plain)(start, None, jnp.zeros(2))
    result = jax.jit(lm.levenberg_marquardt(lambda p, data: counted(p)))(start, None, jnp.zeros(2))
    assert bool(result.converged) and np.allclose(result.params, [1.0, 1.0], atol=1e-8)
    np.testing.assert_allclose(result.params, reference.params, rtol=0, atol=1e-12)
    assert int(result.iterations) == int(reference.iterations)
    tried, taken = asked["residuals"], asked["jacobian"]
    assert len(tried) == int(result.iterations)  # one evaluation of the residuals per step tried
    assert taken[0] == tuple(start) and set(taken[1:]) <= set(tried)
    assert 1 <= len(taken) - 1 < len(tried)  # some steps were rejected, and those had no Jacobian
    # every accepted step moved the parameters, so the Jacobian points are the path's distinct points
    assert len(set(taken)) == len(taken)
