"""The fit result all solvers share, why a solve stopped, and the statistics of an optimum.

A least-squares fit of a residual function ``residual_fn(params, data) -> [m]``
(model minus observation) ends at params [n]; every solver of the package
(`calibration.lm`'s Levenberg-Marquardt, `calibration.minpack`'s MINPACK
cross-check, `calibration.gradient`'s optax descent) returns the same
`FitResult`, with a `Status` saying why it stopped, and fills it by
`fit_statistics` (or `statistics_at`, from residuals and a Jacobian already at
the optimum).

Statistics (the usual linearised estimates at the optimum, J = dr/dparams)::

    s^2        = SSR / (m - n)                  residual variance (NaN if m <= n)
    covariance = s^2 (J^T J)^-1                 formed from an SVD of the
                                                column-scaled J (`equilibrated_svd`,
                                                which `calibration.lm` shares)
    stderr     = sqrt(diag(covariance))
    r2         = 1 - SSR / sum((obs - mean(obs))^2)
    correlation: Pearson's, of observations with fitted values

Directions of J with singular values below round-off get infinite variance
rather than a silent zero.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp

Array = jax.Array
ResidualFn = Callable[[Array, Any], Array]


class Status(enum.IntEnum):
    """Why a solve stopped, each member with its message (as diffrax's `RESULTS`).

    Values, not exceptions, because the solve runs inside jit: there a status
    is an int32 array, on the host ``Status(int(result.status)).message``
    says what it means.
    """

    RUNNING = 0, "running"
    CONVERGED_STEP = 1, "relative step below xtol"
    # actual and predicted relative cost reductions below ftol
    CONVERGED_COST = 2, "relative cost reduction below ftol"
    # residuals orthogonal to the Jacobian's columns within gtol
    CONVERGED_GRADIENT = 3, "gradient below gtol"
    MAX_ITERATIONS = 4, "maximum iterations reached"
    # a start the residuals cannot be evaluated at, or a trust region that
    # collapsed (or a parameter that lost its influence) away from a minimum
    STALLED = 5, "stalled (no step reduces the cost)"

    def __new__(cls, value: int, message: str):
        member = int.__new__(cls, value)
        member._value_ = value
        member.message = message
        return member


@dataclasses.dataclass(frozen=True)
class FitResult:
    """Parameters of a least-squares fit with their uncertainty and goodness of fit.

    Shapes are for one fit; a `jax.vmap`-ed solve gives a leading batch axis on
    every data field.

    Attributes:
      params: [n] fitted parameters, in the order of `names`.
      stderr: [n] standard errors, sqrt(diag(covariance)).
      covariance: [n, n] s^2 (J^T J)^-1 with s^2 = SSR / (m - n); NaN if m <= n.
      correlation_matrix: [n, n] covariance / outer(stderr, stderr).
      residuals: [m] model minus observation at `params`.
      ssr: sum of squared residuals.
      r2: coefficient of determination 1 - SSR / sum((obs - mean(obs))^2), on
        the quantity the residuals are taken on.
      correlation: Pearson correlation of observations with fitted values.
      iterations: iterations the solver used (`calibration.lm`: steps tried,
        each one evaluation of the residuals; MINPACK: its Jacobian
        evaluations).
      converged: whether a convergence test was met (for `calibration.lm`,
        at a stationary point: a tolerance met anywhere else is STALLED).
      status: why the solve stopped, a `Status` value (int32).
      wall_seconds: host wall time of the solve; NaN until the host measures
        it (see `calibration.lm.fit`), and excluding compilation.
      names: parameter names (static).
    """

    params: Array
    stderr: Array
    covariance: Array
    correlation_matrix: Array
    residuals: Array
    ssr: Array
    r2: Array
    correlation: Array
    iterations: Array
    converged: Array
    status: Array
    wall_seconds: Array
    names: tuple[str, ...] = dataclasses.field(default=(), metadata=dict(static=True))

    def value(self, name: str) -> float:
        """The fitted value of the parameter called `name` (one unbatched fit)."""
        return float(self.params[self.names.index(name)])

    def error(self, name: str) -> float:
        """The standard error of the parameter called `name` (one unbatched fit)."""
        return float(self.stderr[self.names.index(name)])

    def as_dict(self) -> dict[str, float]:
        """{name: value} for one unbatched fit."""
        return {name: self.value(name) for name in self.names}


jax.tree_util.register_dataclass(FitResult)


def residuals_and_jacobian(residual_fn: ResidualFn, params: Array, data: Any):
    """r(params) [m] and dr/dparams [m, n] from one forward-mode pass."""
    def both(p):
        r = residual_fn(p, data)
        return r, r
    jacobian, residuals = jax.jacfwd(both, has_aux=True)(params)
    return residuals, jacobian


def column_norms(jacobian: Array) -> Array:
    """|J_j| [n], the Euclidean norms of the Jacobian's columns."""
    return jnp.sqrt(jnp.sum(jacobian**2, axis=0))


def fit_statistics(
    residual_fn: ResidualFn,
    params: Array,
    data: Any,
    observed: Array,
    *,
    iterations: Array,
    status: Array,
    names: Sequence[str] = (),
) -> FitResult:
    """Standard errors, R^2 and correlation of the least-squares optimum `params`.

    The covariance is s^2 (J^T J)^-1 with s^2 = SSR / (m - n) (the usual
    linearised estimate; NaN when m <= n). It is formed from an SVD of the
    column-scaled Jacobian; directions with singular values below round-off get
    infinite variance rather than a silent zero.

    Args:
      residual_fn: r(params, data) -> [m], model minus observation.
      params: [n] the optimum.
      data: anything `residual_fn` takes (a pytree of arrays).
      observed: [m] the observations the residuals are taken on.
      iterations, status: solver bookkeeping to carry into the result.
      names: parameter names.

    Returns:
      A `FitResult` with wall_seconds NaN.
    """
    params = jnp.asarray(params)
    residuals, jacobian = residuals_and_jacobian(residual_fn, params, data)
    return statistics_at(params, residuals, jacobian, observed, iterations=iterations,
                          status=status, names=names)


def equilibrated_svd(jacobian: Array) -> tuple[Array, Array, Array, Array]:
    """(norms [n], U [m, k], s [k], V^T [k, n]): the SVD of J with unit columns,
    J / norms, where norms are the column norms (1 for a zero column)."""
    norms = column_norms(jacobian)
    norms = jnp.where(norms > 0, norms, 1.0)
    u, singular, vt = jnp.linalg.svd(jacobian / norms[None, :], full_matrices=False)
    return norms, u, singular, vt


def statistics_at(params, residuals, jacobian, observed, *, iterations, status, names,
                  svd=None) -> FitResult:
    """`fit_statistics` from residuals [m] and Jacobian [m, n] already at `params`.

    `svd`: `equilibrated_svd(jacobian)` where the caller has it already.
    """
    observed = jnp.asarray(observed, dtype=params.dtype)
    m, n = jacobian.shape
    ssr = jnp.sum(residuals**2)
    variance = jnp.where(m > n, ssr / jnp.maximum(m - n, 1), jnp.nan)

    norms, _, singular, vt = equilibrated_svd(jacobian) if svd is None else svd
    floor = jnp.finfo(params.dtype).eps * max(m, n) * jnp.max(singular)
    inverse_sq = jnp.where(singular > floor, 1.0 / jnp.where(singular > 0, singular, 1.0)**2,
                           jnp.inf)
    scaled_inverse = (vt.T * inverse_sq[None, :]) @ vt
    covariance = variance * scaled_inverse / jnp.outer(norms, norms)
    stderr = jnp.sqrt(jnp.diag(covariance))
    correlation_matrix = covariance / jnp.outer(stderr, stderr)

    fitted = observed + residuals
    centred = observed - jnp.mean(observed)
    r2 = 1.0 - ssr / jnp.sum(centred**2)
    fitted_centred = fitted - jnp.mean(fitted)
    correlation = jnp.sum(centred * fitted_centred) / jnp.sqrt(
        jnp.sum(centred**2) * jnp.sum(fitted_centred**2))

    return FitResult(
        params=params,
        stderr=stderr,
        covariance=covariance,
        correlation_matrix=correlation_matrix,
        residuals=residuals,
        ssr=ssr,
        r2=r2,
        correlation=correlation,
        iterations=jnp.asarray(iterations, dtype=jnp.int32),
        converged=jnp.asarray(
            (status == Status.CONVERGED_STEP) | (status == Status.CONVERGED_COST)
            | (status == Status.CONVERGED_GRADIENT)),
        status=jnp.asarray(status, dtype=jnp.int32),
        wall_seconds=jnp.asarray(jnp.nan, dtype=params.dtype),
        names=tuple(names),
    )
