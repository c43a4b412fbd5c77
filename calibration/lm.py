"""Levenberg-Marquardt least squares in JAX, after MINPACK's trust-region design.

A fit is a residual function ``residual_fn(params, data) -> [m]`` (model minus
observation, in the observation's units), a start ``params0`` of shape [n] and
the observations ``observed`` [m] that the goodness of fit is measured against.

`levenberg_marquardt` builds a pure ``solve(params0, data, observed) ->
FitResult`` that runs a fixed maximum number of iterations inside
`jax.lax.while_loop`, so it jit-compiles once per shape and `jax.vmap`s over
datasets or starting points. `fit` runs a solve on the host and records its
wall time; `fit_minpack` (`calibration.minpack`, re-exported here) runs
scipy's MINPACK on the same residuals and returns the same result type, as an
independent check. That result (`FitResult`), the solve's `Status` and
`fit_statistics` live in `calibration.fit_result` and are re-exported here.

Method: the trust-region Levenberg-Marquardt of MINPACK's ``lmder`` (More
1978, "The Levenberg-Marquardt algorithm: implementation and theory", Lecture
Notes in Mathematics 630; More, Garbow & Hillstrom 1980, MINPACK-1, ANL-80-74).
Each iteration minimises ``|J d + r|^2`` subject to ``|D d| <= delta``, D the
running maximum of J's column norms (Marquardt's diag(J^T J) scaling, kept
monotone so that a column that vanishes briefly cannot blow a step up), which
is the damped step ``min |J d + r|^2 + par |D d|^2`` with the
Levenberg-Marquardt parameter par found from delta (More's secular equation,
sec. 5); the first radius is ``step_bound * |D params0|``. The radius grows
after a step whose gain ratio (actual over predicted reduction of the cost) is
above 3/4 and shrinks after one below 1/4 (More's sec. 4, MINPACK's
constants); a step is taken if its gain ratio is above ``accept_ratio``. The
step is solved by an SVD of the column-scaled Jacobian rather than by normal
equations, because eq. (3)'s exponential segment has columns that differ by
~1e4 in scale and J^T J would square that conditioning; with the SVD the
secular equation costs O(n) per Newton step.

A stop is reported as converged only at a stationary point: residuals
orthogonal to every column (gtol), or a radius or cost reduction below xtol or
ftol at a point where the Gauss-Newton step is small or would hardly lower
the cost, and where no parameter has lost its influence. A stop by xtol or
ftol anywhere else (the radius collapsed on a plateau of the cost, e.g. an
exponential that underflowed) is STALLED, never converged. Checked against
NIST's StRD nonlinear-regression suite (``tests/test_calibration_nist.py``,
``docs/lm_nist.md``).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from calibration.fit_result import (  # noqa: F401  (the fit result, re-exported for callers)
    Array,
    FitResult,
    ResidualFn,
    Status,
    column_norms,
    equilibrated_svd,
    fit_statistics,
    residuals_and_jacobian,
    statistics_at,
)
from calibration.minpack import fit_minpack  # noqa: F401  (the cross-check, re-exported)


from calibration.errors import CalibrationInputError  # noqa: E402,F401  (its home has no JAX; re-exported)


# The members under their old module-level names, and their messages by value.
RUNNING = Status.RUNNING
CONVERGED_STEP = Status.CONVERGED_STEP
CONVERGED_COST = Status.CONVERGED_COST
CONVERGED_GRADIENT = Status.CONVERGED_GRADIENT
MAX_ITERATIONS = Status.MAX_ITERATIONS
STALLED = Status.STALLED
STATUS_NAMES = {status: status.message for status in Status}


@dataclasses.dataclass(frozen=True)
class LMConfig:
    """Stopping and trust-region settings of `levenberg_marquardt` (static).

    Attributes:
      max_iterations: hard cap on iterations, each one step tried: one
        evaluation of the residuals, and of their Jacobian where the step
        is taken (MINPACK's ``lmder`` evaluates them so too), fixed so the
        loop compiles once. 1000: NIST's hardest problems take 300-800
        from their far starts.
      xtol: stop when the trust radius delta <= xtol |D params|.
      ftol: stop when actual and predicted relative cost reductions <= ftol
        (or, as here, below round-off when ftol is smaller). The cost is
        quadratic in the distance to the optimum, so this test resolves
        parameters only to ~sqrt(ftol): it is kept far below xtol**2 and
        serves as a backstop; xtol and gtol end a normal solve.
      gtol: stop when max_j |J_j . r| / (|J_j| |r|) <= gtol.
      step_bound: the first trust radius, in units of |D params0| (MINPACK's
        ``factor``, whose default is 100). On NIST's StRD from its 54 starts
        0.1 to 10 solve all; 100 and more lose BoxBOD's first start (the
        first step throws b2 onto the plateau exp(-b2 x) ~ 0, as MINPACK's
        does), 0.01 and less MGH10's first. On eq. (4) (Table 6's first 15
        draws) from 256 starts drawn log-uniformly at 0.3x-3x of Table 7,
        10 reaches the optimum from 241 (as MINPACK), 1 from 252 (the other
        4 drift towards m_h -> -inf, where eq. (4) tends to a parabola, to
        the iteration cap) and 0.1 from 255; 1 sits in the middle of the
        range that solves NIST's suite. (This solver's earlier first step,
        damped by 1, reached it from 253 but reported convergence at the
        other 3, and lost MGH10's first start to a drift of b1 to 1e-51.)
      accept_ratio: smallest gain ratio for which a step is taken.
      stationarity: a stop by xtol or ftol counts as converged only where the
        Gauss-Newton step from the final point is below stationarity
        |D params|, or would lower the cost by less than a fraction
        stationarity**2 of it. At NIST's certified minima the step is below
        5e-8 and the fraction below 2e-14 (but for Lanczos1, whose residuals
        are round-off, RSS 1e-25: there the step is below 3e-13); where a
        radius collapses on a plateau they are O(1) or more.
    """

    max_iterations: int = 1000
    xtol: float = 1e-10
    ftol: float = 1e-20
    gtol: float = 1e-12
    step_bound: float = 1.0
    accept_ratio: float = 1e-4
    stationarity: float = 1e-5


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class _LMState:
    params: Array
    residuals: Array
    jacobian: Array
    scale: Array
    radius: Array
    damping: Array
    first: Array
    iteration: Array
    status: Array


def _cosines(residuals: Array, jacobian: Array) -> Array:
    """|J_j . r| / (|J_j| |r|) [n], zero for a zero column or residual."""
    norms = column_norms(jacobian)
    rnorm = jnp.linalg.norm(residuals)
    return jnp.abs(jacobian.T @ residuals) / (jnp.where(norms > 0, norms, 1.0)
                                              * jnp.where(rnorm > 0, rnorm, 1.0))


def _kept(singular: Array, shape) -> Array:
    """Singular values above round-off (those a Gauss-Newton step may invert)."""
    floor = jnp.finfo(singular.dtype).eps * max(shape) * singular[0]
    return singular > floor


def _damping_for_radius(singular: Array, coefficients: Array, radius: Array,
                        damping: Array, shape) -> Array:
    """The Levenberg-Marquardt parameter par >= 0 whose step has |q| ~ radius.

    In the scaled variables q = D d with J D^-1 = U S V^T and c = U^T r, the
    damped step is q(par) = -V diag(s / (s^2 + par)) c. par = 0 (the
    Gauss-Newton step, round-off singular values left out) where that step is
    no longer than 1.1 radius; otherwise par solves | |q(par)| - radius | <=
    0.1 radius by More's safeguarded Newton iteration on 1/|q| (More 1978,
    sec. 5; MINPACK's ``lmpar``), started from the previous par and kept
    between a lower bound (a Newton step on |q| - radius from 0, which |q|'s
    convexity keeps below the root; 0 without full rank) and |S c| / radius.
    """
    s, c = singular, coefficients
    kept = _kept(s, shape)
    tiny = jnp.finfo(s.dtype).tiny
    radius = jnp.maximum(radius, tiny)
    inverse = jnp.where(kept, 1.0 / jnp.where(kept, s, 1.0), 0.0)
    gauss_newton = jnp.linalg.norm(inverse * c)
    gradient = jnp.linalg.norm(s * c)
    slope = jnp.sum((inverse**2 * c)**2)
    lower = jnp.where(jnp.all(kept) & (slope > 0),
                      (gauss_newton - radius) * gauss_newton / jnp.where(slope > 0, slope, 1.0),
                      0.0)
    lower = jnp.maximum(lower, 0.0)
    upper = gradient / radius

    def bracketed(par, lower, upper):
        # par if inside the bounds, else MINPACK's fallback between them.
        inside = (par > lower) & (par < upper)
        return jnp.where(inside, par, jnp.maximum(1e-3 * upper, jnp.sqrt(lower * upper)))

    def newton(_, carry):
        par, lower, upper, done = carry
        trial = bracketed(par, lower, upper)
        t = s**2 + jnp.maximum(trial, tiny)
        norm = jnp.linalg.norm(s * c / t)
        excess = norm - radius
        curvature = jnp.sum((s * c)**2 / t**3)
        step = norm**2 / jnp.maximum(curvature, tiny) * excess / radius
        close = jnp.abs(excess) <= 0.1 * radius
        # Once within 10 % the carry is frozen (a fixed count keeps it vmap-able).
        keep = done | close
        return (jnp.where(done, par, jnp.where(close, trial, trial + step)),
                jnp.where(keep | (excess <= 0), lower, trial),
                jnp.where(keep | (excess > 0), upper, trial),
                keep)

    par = jnp.where(damping > 0, jnp.clip(damping, lower, upper),
                    gradient / jnp.maximum(gauss_newton, tiny))
    par, lower, upper, done = jax.lax.fori_loop(
        0, 20, newton, (par, lower, upper, jnp.asarray(False)))
    par = jnp.where(done, par, bracketed(par, lower, upper))
    return jnp.where(gauss_newton <= 1.1 * radius, 0.0, par)


def _saturated(jacobian: Array, scale: Array) -> Array:
    """Whether a parameter has lost its influence: its column fell below round-off
    of the largest norm it had (e.g. an exponential that underflowed), or it
    never had any. No step can move it, so no tolerance met there is a minimum."""
    eps = jnp.finfo(jacobian.dtype).eps
    return jnp.any((column_norms(jacobian) <= eps * scale) & (scale > 0))


def _near_minimum(params: Array, residuals: Array, svd, scale: Array,
                  stationarity: float) -> Array:
    """Whether the Gauss-Newton step from `params` is below stationarity |D params|
    or would lower the cost by less than a fraction stationarity**2 of it.

    The step is taken on the equilibrated Jacobian (`svd`, its
    `equilibrated_svd`; unit columns, round-off singular values left out), so
    that a column that has shrunk but not vanished still counts at its own
    scale.
    """
    norms, u, s, vt = svd
    kept = _kept(s, (u.shape[0], vt.shape[1]))
    c = jnp.where(kept, u.T @ residuals, 0.0)
    cost = jnp.sum(residuals**2)
    fraction = jnp.sum(c**2) / jnp.where(cost > 0, cost, 1.0)
    step = -(vt.T @ (c / jnp.where(kept, s, 1.0))) / norms
    small_step = (jnp.linalg.norm(scale * step)
                  <= stationarity * jnp.linalg.norm(scale * params))
    return small_step | (fraction <= stationarity**2)


def levenberg_marquardt(
    residual_fn: ResidualFn,
    names: Sequence[str] = (),
    config: LMConfig = LMConfig(),
) -> Callable[[Array, Any, Array], FitResult]:
    """Builds a pure, jit-able and vmap-able Levenberg-Marquardt solve.

    Args:
      residual_fn: r(params [n], data) -> [m], model minus observation. It must
        be a JAX function of params; data is any pytree of arrays.
      names: the n parameter names, carried into the result.
      config: stopping and trust-region settings (static).

    Returns:
      solve(params0 [n], data, observed [m]) -> FitResult. Errors inside the
      solve are values: `status` says why it stopped and `converged` whether a
      tolerance was met at a stationary point.
    """
    names = tuple(names)

    def solve(params0: Array, data: Any, observed: Array) -> FitResult:
        params0 = jnp.asarray(params0)
        dtype = params0.dtype
        eps = float(jnp.finfo(dtype).eps)
        ftol, xtol = max(config.ftol, eps), max(config.xtol, eps)
        residuals, jacobian = residuals_and_jacobian(residual_fn, params0, data)
        norms = column_norms(jacobian)
        scale = jnp.where(norms > 0, norms, 1.0)
        start_norm = jnp.linalg.norm(scale * params0)
        finite = jnp.all(jnp.isfinite(residuals)) & jnp.all(jnp.isfinite(jacobian))
        state = _LMState(
            params=params0,
            residuals=residuals,
            jacobian=jacobian,
            scale=scale,
            radius=config.step_bound * jnp.where(start_norm > 0, start_norm, 1.0),
            damping=jnp.asarray(0.0, dtype),
            first=jnp.asarray(True),
            iteration=jnp.asarray(0, jnp.int32),
            # A start the residuals cannot be evaluated at is reported, not iterated;
            # one that is already stationary is not moved.
            status=jnp.select(
                [~finite, jnp.max(_cosines(residuals, jacobian)) <= config.gtol],
                [STALLED, CONVERGED_GRADIENT], RUNNING).astype(jnp.int32),
        )

        def running(state: _LMState):
            return (state.status == RUNNING) & (state.iteration < config.max_iterations)

        def step(state: _LMState) -> _LMState:
            r, J = state.residuals, state.jacobian
            rnorm = jnp.linalg.norm(r)
            scale = jnp.maximum(state.scale, column_norms(J))

            u, singular, vt = jnp.linalg.svd(J / scale[None, :], full_matrices=False)
            c = u.T @ r
            par = _damping_for_radius(singular, c, state.radius, state.damping, J.shape)
            kept = _kept(singular, J.shape)
            filtered = jnp.where(par > 0, singular / (singular**2 + par),
                                 jnp.where(kept, 1.0 / jnp.where(kept, singular, 1.0), 0.0))
            scaled_step = -vt.T @ (filtered * c)
            delta = scaled_step / scale
            step_norm = jnp.linalg.norm(scaled_step)
            # The first radius only bounds the first step: then it is that step's length.
            radius = jnp.where(state.first, jnp.minimum(state.radius, step_norm), state.radius)
            trial = state.params + delta

            def gain(rnorm_new):
                """(gain ratio, actual, predicted, directional) of the step for the
                trial's |r|: reductions relative to the cost |r|^2 (More 1978,
                eqs. 4.4-4.5)."""
                safe_rnorm = jnp.where(rnorm > 0, rnorm, 1.0)
                actual = jnp.where(0.1 * rnorm_new < rnorm, 1.0 - (rnorm_new / safe_rnorm)**2, -1.0)
                linear = (jnp.linalg.norm(J @ delta) / safe_rnorm)**2
                damped = par * (step_norm / safe_rnorm)**2
                predicted = linear + 2.0 * damped
                ratio = jnp.where(predicted != 0, actual / jnp.where(predicted != 0, predicted, 1.0), 0.0)
                return ratio, actual, predicted, -(linear + damped)

            # The residuals alone at the trial; their Jacobian only where the
            # step is taken (MINPACK's lmder does the same): an ensemble fit's
            # Jacobian costs n times its residuals' simulations.
            r_new = residual_fn(trial, data)
            finite_r = jnp.all(jnp.isfinite(r_new))
            wanted = finite_r & (gain(jnp.where(finite_r, jnp.linalg.norm(r_new), jnp.inf))[0]
                                 >= config.accept_ratio)
            J_new = jax.lax.cond(wanted, lambda: residuals_and_jacobian(residual_fn, trial, data)[1], lambda: J)
            finite = finite_r & jnp.all(jnp.isfinite(J_new))
            rnorm_new = jnp.where(finite, jnp.linalg.norm(r_new), jnp.inf)
            ratio, actual, predicted, directional = gain(rnorm_new)

            # MINPACK's radius update: shrink by a factor in [0.1, 0.5] chosen from a
            # quadratic fit along the step, grow to twice the step on a good one.
            shrink = jnp.where(actual >= 0, 0.5,
                               0.5 * directional / (directional + 0.5 * actual))
            shrink = jnp.where((0.1 * rnorm_new >= rnorm) | (shrink < 0.1), 0.1, shrink)
            poor = ratio <= 0.25
            good = ~poor & ((par == 0) | (ratio >= 0.75))
            radius = jnp.select([poor, good],
                                [shrink * jnp.minimum(radius, 10.0 * step_norm), 2.0 * step_norm],
                                radius)
            par = jnp.select([poor, good], [par / shrink, 0.5 * par], par)
            accept = finite & (ratio >= config.accept_ratio)

            params = jnp.where(accept, trial, state.params)
            r_end = jnp.where(accept, r_new, r)
            J_end = jnp.where(accept, J_new, J)
            # Tolerances below round-off are met at round-off (MINPACK's info 6-7).
            small_reduction = ((jnp.abs(actual) <= ftol) & (predicted <= ftol) & (ratio <= 2.0))
            small_radius = radius <= xtol * jnp.linalg.norm(scale * params)
            gradient = accept & (jnp.max(_cosines(r_end, J_end)) <= config.gtol)
            status = jnp.select(
                [gradient, small_reduction, small_radius],
                [CONVERGED_GRADIENT, CONVERGED_COST, CONVERGED_STEP],
                RUNNING).astype(jnp.int32)

            return _LMState(
                params=params,
                residuals=r_end,
                jacobian=J_end,
                scale=scale,
                radius=radius,
                damping=par,
                first=state.first & ~accept,
                iteration=state.iteration + 1,
                status=status,
            )

        state = jax.lax.while_loop(running, step, state)
        # A tolerance met away from a minimum is a stall, never convergence.
        scale = jnp.maximum(state.scale, column_norms(state.jacobian))
        saturated = _saturated(state.jacobian, scale)
        svd = equilibrated_svd(state.jacobian)  # also the covariance's
        near_minimum = _near_minimum(state.params, state.residuals, svd, scale,
                                     config.stationarity)
        by_tolerance = (state.status == CONVERGED_STEP) | (state.status == CONVERGED_COST)
        stalled = ((by_tolerance & ~near_minimum)
                   | ((by_tolerance | (state.status == CONVERGED_GRADIENT)) & saturated))
        status = jnp.select([state.status == RUNNING, stalled], [MAX_ITERATIONS, STALLED],
                            state.status).astype(jnp.int32)
        # The carried residuals and Jacobian are those at the final params.
        return statistics_at(state.params, state.residuals, state.jacobian, observed,
                              iterations=state.iteration, status=status, names=names, svd=svd)

    return solve


def _signature(args) -> tuple:
    leaves, treedef = jax.tree_util.tree_flatten(args)
    return treedef, tuple((leaf.shape, leaf.dtype) for leaf in leaves)


class CompiledSolve:
    """A jitted solve that is compiled once per input signature and timed on the host.

    Wrapping a solve in this class keeps the compile outside the measured wall
    time: `wall_seconds` of the returned result is the execution alone.
    """

    def __init__(self, solve: Callable[..., FitResult]):
        self._jitted = jax.jit(solve)
        self._compiled: dict = {}

    def __call__(self, *args) -> FitResult:
        args = jax.tree_util.tree_map(jnp.asarray, args)
        key = _signature(args)
        compiled = self._compiled.get(key)
        if compiled is None:
            compiled = self._jitted.lower(*args).compile()
            self._compiled[key] = compiled
        start = time.perf_counter()
        result = jax.block_until_ready(compiled(*args))
        elapsed = time.perf_counter() - start
        return dataclasses.replace(
            result, wall_seconds=jnp.full_like(result.wall_seconds, elapsed))


def fit(solve: Callable[..., FitResult] | CompiledSolve, params0, data, observed) -> FitResult:
    """Runs `solve(params0, data, observed)` and records its host wall time.

    `solve` is either a `CompiledSolve` (compiled once per shape; the wall time
    excludes compilation) or any callable returning a `FitResult`, whose wall
    time then includes whatever compiling it does.
    """
    if isinstance(solve, CompiledSolve):
        return solve(params0, data, observed)
    start = time.perf_counter()
    result = jax.block_until_ready(solve(params0, data, observed))
    elapsed = time.perf_counter() - start
    return dataclasses.replace(result, wall_seconds=jnp.full_like(result.wall_seconds, elapsed))


def require_points(name: str, count: int, n_params: int) -> None:
    """Raises CalibrationInputError unless there are more points than parameters.

    One point more than parameters is the least that leaves a residual variance
    (m - n > 0) to scale the standard errors with.
    """
    if count <= n_params:
        raise CalibrationInputError(
            f"{name}: {count} usable point(s), but fitting {n_params} parameter(s) "
            f"needs at least {n_params + 1}")


def require_finite(name: str, **arrays) -> None:
    """Raises CalibrationInputError if any of the named arrays holds NaN or inf."""
    for label, array in arrays.items():
        array = np.asarray(array, dtype=np.float64)
        if not np.all(np.isfinite(array)):
            bad = int(np.sum(~np.isfinite(array)))
            raise CalibrationInputError(f"{name}: {label} has {bad} non-finite value(s)")
