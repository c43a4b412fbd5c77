"""Fit the draw's own parameters to reference data, every simulation a member of an ensemble.

A :class:`Problem` is a scene, the :class:`~calibration.draw_params.Parameter`\\ s
to fit, the :class:`~calibration.draw_objectives.Target`\\ s to match and the
seeds each parameter point runs with. Every evaluation runs its members
through :func:`calibration.ensemble.run_ensemble` (cached, resumable, on a
local pool or Dask) in ``Problem.out``. Two methods, on the same weighted
least squares (:func:`calibration.draw_objectives.scatter_sigma`):

- :func:`fit_lm`: the project's Levenberg-Marquardt (:mod:`calibration.lm`),
  whose residuals and Jacobian come from the ensemble through a host
  callback: at each step it tries, the members at that point; where it
  takes the step, also the members at one forward step per parameter (the
  Jacobian there), with common random numbers (the same seeds,
  hence the same packing and filling, on both sides of a difference),
  averaged over the seeds. The step is a fraction of the bounds' width on
  the parameter's scale (10 % by default: a factor 4 in the bond modulus),
  above the chaos floor that docs/calibrate_draw.md measured (a change of
  5-10 % in the modulus moves one seed's barrier sag at random, by as much
  as the scatter between seeds; a factor 3 moves every seed's the same
  way): a smaller difference measures chaos, not the parameter, and the
  Jacobian is a secant over the step.
- :func:`sweep`: the paper's trial and error, a grid of the same parameters.

Derivatives through the rollout are not used: docs/gradient_horizon.md
measured, per fitted parameter, AD and finite differences agreeing over at
most ~700-1,600 steps (20-40 ms) of flow, while the first number a draw
gives (the column after the first draw) lies one draw (0.5 s, ~6,450 steps
of the quick scene) after the opening; :func:`calibration.draw_gradient.refusal`
says so per parameter.

Uncertainty: residuals are (mean over seeds - reference) / sigma, sigma the
standard error of that mean from the seed scatter (plus the reference's own
error and a resolution floor). A member's numbers are correlated from draw
to draw (the mass drawn accumulates, the barrier carries its sag over), so
the residuals' errors have a covariance, not just the weights' variances:
:func:`calibration.draw_objectives.scatter_covariance`, the seeds' variances
at the fitted point and its steps, their correlation pooled over every
point the fit ran (a twin's data add their own sigma, correlated as the
members are). The covariance of the internal parameters
is the least squares' sandwich H^-1 J^T C J H^-1 (H = J^T J, C that
covariance over sigma sigma^T; H^-1 alone when the errors are
independent), times chi^2 over its expectation
where that exceeds 1 (a misfit the scatter does not explain widens it):
the spread of the fit over repetitions with other seeds, the seed scatter
of data and model included, to first order over the step. It leaves out
the chaos left in the secant. Standard errors are given in the
parameters' own units (the delta method for log-scale ones) and, for
log-scale ones, of log10 (``DrawFit.stderr_log10``).
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from pathlib import Path
from typing import Callable, Optional, Sequence, Union

import numpy as np

from calibration import draw_objectives as objectives
from calibration import ensemble
from calibration.draw_params import Parameter
from calibration.lm import CalibrationInputError
from jaxdraw.draw.scenes import DrawSetup

__all__ = ["Problem", "DrawFit", "Evaluator", "fit_lm", "sweep", "response_surface", "surface_point",
           "SURFACE_REACH", "SURFACE_LEVEL", "SURFACE_WORSE"]


@dataclasses.dataclass(frozen=True)
class Problem:
    """What to fit. scene: 'quick', 'paper' or a DrawSetup; changes: fixed changes
    of every member (max_draws, say); parameters, targets; seeds: of every point;
    out: the members' folder; workers / scheduler / pool: as run_ensemble takes them."""

    scene: Union[str, DrawSetup]
    parameters: tuple
    targets: tuple
    seeds: tuple
    out: Path
    changes: tuple = ()
    workers: Optional[int] = None
    scheduler: object = None
    pool: object = None

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.parameters]

    def reference(self) -> np.ndarray:
        return np.concatenate([t.value for t in self.targets])


@dataclasses.dataclass
class DrawFit:
    """A fit's outcome: method, params and stderr ({name: value}, the parameter's units),
    correlation [n][n], stderr_log10 ({name: standard error of log10 of the
    value} for the log-scale parameters: a factor 10**s either side),
    iterations, simulations (distinct members it needed),
    wall_seconds, workers, chi2 and dof at the best point, status (words),
    fitted [K] (mean over seeds at the best point) beside reference [K] and
    sigma [K], start_fitted [K] (lm: the mean over seeds at the start
    point, for the misfit before and after), hangup_share (mass hang-up clearing pulled out over the mass
    drawn, mean over the best point's seeds), history (one row per member),
    grid (sweep: internal coordinates [P, n] and chi2 [P]), derivative (lm: which
    finite difference gave the Jacobian, in words)."""

    method: str
    params: dict
    stderr: dict
    correlation: list
    iterations: int
    simulations: int
    wall_seconds: float
    workers: int
    chi2: float
    dof: int
    status: str
    fitted: np.ndarray
    reference: np.ndarray
    sigma: np.ndarray
    hangup_share: float
    history: list
    grid: Optional[dict] = None
    converged: bool = True
    stderr_log10: dict = dataclasses.field(default_factory=dict)
    derivative: str = ""
    start_fitted: Optional[np.ndarray] = None  # lm: the seeds' mean at the start, beside ``fitted``
    lm_params: Optional[dict] = None  # lm: the LM's best point, where the response surface moved the answer
    surface: Optional[dict] = None  # lm: the response surface (points, lack_of_fit, used, why), or None

    def record(self) -> dict:
        """fit.json's content."""
        return dict(method=self.method, params=self.params, stderr=self.stderr, correlation=self.correlation,
                    iterations=self.iterations, simulations=self.simulations, wall_seconds=self.wall_seconds,
                    workers=self.workers, chi2=self.chi2, dof=self.dof, status=self.status,
                    converged=self.converged, hangup_share=self.hangup_share, stderr_log10=self.stderr_log10,
                    derivative=self.derivative,
                    **({} if self.lm_params is None else dict(lm_params=self.lm_params, surface=self.surface)))


class Evaluator:
    """Runs parameter points (internal coordinates) as ensembles and keeps every member's row."""

    def __init__(self, problem: Problem, on_progress: Optional[Callable[[dict], None]] = None):
        self.problem, self.on_progress = problem, on_progress
        self.history: list[dict] = []
        self.keys: set = set()
        self.evaluations = 0
        self.workers = 0
        self.records: dict = {}  # tuple(u) -> records of its seeds

    def values(self, u) -> dict:
        return {p.name: p.external(x) for p, x in zip(self.problem.parameters, u)}

    def run(self, points: Sequence[tuple[str, np.ndarray]]) -> np.ndarray:
        """Member vectors [P, S, K] at ``points`` ((role, u) pairs); NaN for a failed member."""
        pb = self.problem
        members = [ensemble.Member(pb.scene, {**dict(pb.changes), **self.values(u)}, seed)
                   for _, u in points for seed in pb.seeds]
        seen = {}

        def progress(info):
            seen.update(workers=max(seen.get("workers", 0), info["running"]))
            if self.on_progress is not None:
                self.on_progress(info)

        recs = ensemble.run_ensemble(members, pb.out, workers=pb.workers, scheduler=pb.scheduler, pool=pb.pool,
                                     on_progress=progress)
        self.workers = max(self.workers, seen.get("workers", 0), 1 if pb.scheduler is None else 0)
        self.evaluations += 1
        S, K = len(pb.seeds), sum(t.value.size for t in pb.targets)
        out = np.full((len(points), S, K), np.nan)
        for i, (role, u) in enumerate(points):
            group = recs[i * S:(i + 1) * S]
            self.records[tuple(np.round(u, 12))] = group
            for j, rec in enumerate(group):
                row = dict(evaluation=self.evaluations, role=role, seed=rec["seed"], **self.values(u),
                           status=rec["status"], draws=None, total_mass=None, hangup_mass=None,
                           member=Path(rec["folder"]).name if rec.get("folder") else None, error=rec.get("error"))
                if rec["status"] in ("done", "cached"):
                    self.keys.add(rec["key"])
                    obs = objectives.observables(rec)
                    out[i, j] = np.concatenate([objectives.member_vector(t, obs) for t in pb.targets])
                    row.update(draws=rec["results"]["draws"], total_mass=obs.total_mass, hangup_mass=obs.hangup_mass)
                self.history.append(row)
        return out

    def hangup_share(self, u) -> float:
        recs = [r for r in self.records.get(tuple(np.round(u, 12)), []) if r["results"]]
        shares = [r["results"]["hangup_mass"] / r["results"]["total_mass"] for r in recs
                  if r["results"]["total_mass"] > 0]
        return float(np.mean(shares)) if shares else math.nan


def _nanmean(values: np.ndarray, axis: int) -> np.ndarray:
    """np.nanmean, NaN without a warning where every value is missing."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(values, axis=axis)


def _sigma_given(sigma: np.ndarray, seed_var: np.ndarray, per_seed: np.ndarray) -> np.ndarray:
    """The weights' sigma [..., K] of a mean over the seeds of ``per_seed``
    [..., S, K] that give each number: sigma^2 + s^2 (1 / S' - 1 / S), s^2
    ``seed_var`` [K] (one member's variance between seeds), S' the seeds
    that gave it. A member that stopped early (a draw that jammed) leaves
    its point's mean to fewer seeds, which scatters more: weighed as if all
    S had given it, that point's chaos would look like a better fit."""
    S = per_seed.shape[-2]
    given = np.maximum(np.sum(np.isfinite(per_seed), axis=-2), 1)
    return np.sqrt(sigma**2 + seed_var * (1.0 / given - 1.0 / S))


def _chi2(vectors: np.ndarray, reference: np.ndarray, sigma: np.ndarray,
          seed_var: Optional[np.ndarray] = None) -> np.ndarray:
    """chi^2 [P] of the seeds' mean at each point (sigma widened where seeds are
    missing, :func:`_sigma_given`, given ``seed_var``); inf where no seed gives a number."""
    mean = _nanmean(vectors, axis=1) if vectors.shape[1] > 1 else vectors[:, 0]
    if seed_var is not None:
        sigma = _sigma_given(sigma, seed_var, vectors)
    r = (mean - reference) / sigma
    return np.where(np.all(np.isfinite(r), axis=1), np.sum(r**2, axis=1), np.inf)


def _external_stderr(parameters, u, cov_u) -> tuple[dict, list, dict]:
    """(stderr in the parameters' units, correlation, stderr of log10 for the log-scale ones)."""
    se_u = np.sqrt(np.maximum(np.diag(cov_u), 0.0))
    stderr, log10 = {}, {}
    for p, x, s in zip(parameters, u, se_u):
        v = p.external(x)
        stderr[p.name] = float(v * math.log(10.0) * s) if p.log else float(s)
        if p.log:
            log10[p.name] = float(s)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov_u / np.outer(se_u, se_u)
    return stderr, [[float(c) for c in row] for row in corr], log10


def _covariance(jacobian: np.ndarray, noise: np.ndarray, chi2: float) -> np.ndarray:
    """The covariance of the internal parameters of a weighted least squares
    whose residuals' errors have the covariance ``noise`` [K, K] (the identity
    when they are independent with the weights' sigma): the sandwich
    H^-1 J^T noise J H^-1, H = J^T J, times chi^2 over its expectation
    trace((I - J H^-1 J^T) noise) where that exceeds 1 (K - n for the
    identity: a misfit the scatter does not explain widens it)."""
    jtj = jacobian.T @ jacobian
    try:
        inv = np.linalg.inv(jtj)
    except np.linalg.LinAlgError:
        return np.full(jtj.shape, np.inf)
    cov = inv @ jacobian.T @ noise @ jacobian @ inv
    expected = float(np.trace((np.eye(len(noise)) - jacobian @ inv @ jacobian.T) @ noise))
    return cov * max(1.0, chi2 / expected) if expected > 0 else cov


def _missing(vectors: np.ndarray, targets) -> str:
    labels = [t.label or t.kind for t in targets for _ in range(t.value.size)]
    bad = sorted({labels[k] for k in np.flatnonzero(~np.all(np.isfinite(vectors), axis=(0, 1)))})
    return ", ".join(bad)


def _moved(u, k: int, value: float) -> np.ndarray:
    """u with its k-th coordinate set to value."""
    out = np.array(u, float)
    out[k] = value
    return out


def fit_lm(problem: Problem, start: dict, *, step: float = 0.1, max_iterations: int = 8,
           xtol: float = 1e-2, central: bool = False, surface: bool = True, on_progress=None) -> DrawFit:
    """Levenberg-Marquardt from ``start`` ({name: value}) with ensemble finite differences.

    step: the forward difference, a fraction of each parameter's bounds'
    width in internal coordinates (backward where the forward step would
    leave the bounds). max_iterations: LM iterations, each one step tried:
    the seeds' members at the step, and where the step is taken the n
    points of its Jacobian times the seeds (a rejected step costs the seeds'
    members alone). xtol: LM's relative radius at which it stops. central:
    central differences instead, a step either side (each cut at the
    bounds), 2n points per Jacobian: a secant across the
    centre, for a parameter whose effect flattens towards one end of its
    range (a barrier stiff enough to bridge the column). The weights come
    from the seed scatter at the start point and its steps (pooled over
    those points' seeds), fixed for the fit. surface: the answer from a
    linear response surface through every point the fit ran
    (:func:`response_surface`), where it fits them, at the cost of one more
    point's S members; False: the LM's best point.
    """
    import jax
    import jax.numpy as jnp

    from calibration.lm import LMConfig, Status, levenberg_marquardt

    t0 = time.perf_counter()
    pars = problem.parameters
    n, S = len(pars), len(problem.seeds)
    if S < 2:
        raise CalibrationInputError("the weights come from the scatter between seeds: give at least two seeds")
    u0 = np.array([p.internal(start[p.name]) for p in pars])
    ref = problem.reference()
    K = ref.size
    ev = Evaluator(problem, on_progress)
    cache: dict = {}
    state = dict(sigma=None)

    lo = np.array([p.internal(p.low) for p in pars])
    hi = np.array([p.internal(p.high) for p in pars])

    def onto_bounds(u):
        return np.array([p.internal(p.external(x)) for p, x in zip(pars, u)])

    def residuals(per_seed):
        """(the seeds' mean [K], its residuals [K]) of one point's members [S, K]."""
        mean = _nanmean(per_seed, axis=0)
        return mean, (mean - ref) / _sigma_given(state["sigma"], state["seed_var"], per_seed)

    def host(u, jacobian=True):
        """(r, J) at u; J only where asked: the LM asks for the residuals alone
        at a step it tries, and for their Jacobian (the steps' members) only
        where it takes the step, so a rejected step costs S members, not
        (1 + n) S or (1 + 2n) S."""
        u = np.asarray(u, float)
        key = tuple(np.round(u, 12))
        if key not in cache:
            u = onto_bounds(u)
            cache[key] = dict(u=u, vecs=ev.run([("centre", u)]), J=None, points=[u])
        entry = cache[key]
        u = entry["u"]
        if jacobian and entry["J"] is None:
            h = np.array([step * p.width() for p in pars])
            if central:
                plus, minus = np.minimum(u + h, hi), np.maximum(u - h, lo)
                points = ([(f"step+:{p.name}", _moved(u, k, plus[k])) for k, p in enumerate(pars)]
                          + [(f"step-:{p.name}", _moved(u, k, minus[k])) for k, p in enumerate(pars)])
                h = plus - minus
            else:
                h = np.where(u + h > hi + 1e-12, -h, h)
                points = [(f"step:{p.name}", _moved(u, k, u[k] + h[k])) for k, p in enumerate(pars)]
            entry["vecs"] = np.concatenate([entry["vecs"], ev.run(points)])
            entry["points"] = entry["points"] + [v for _, v in points]
            vecs = entry["vecs"]
            if state["sigma"] is None:
                if not np.all(np.isfinite(vecs[0])):
                    raise CalibrationInputError(f"the members at the start cannot give {_missing(vecs[:1], problem.targets)}"
                                                " (for a relative target: the column must reach the top; "
                                                "raise --max-draws)")
                # The scatter between seeds, pooled over the start and its steps: (1 + n)(S - 1) degrees of freedom.
                state["sigma"] = objectives.scatter_sigma(problem.targets, vecs, S)
                state["seed_var"] = np.diag(objectives.seed_covariance(vecs))
            # Common random numbers: each seed's difference, then their mean.
            ahead, behind = (vecs[1:n + 1], vecs[n + 1:]) if central else (vecs[1:], vecs[:1])
            entry["J"] = np.nanmean(ahead - behind, axis=1).T / h[None, :] / state["sigma"][:, None]
        entry["centre"], r = residuals(entry["vecs"][0])
        return r, entry["J"]

    f64 = jax.ShapeDtypeStruct
    shapes = (f64((K,), jnp.float64), f64((K, n), jnp.float64))

    @jax.custom_jvp
    def residual(u):
        return jax.pure_callback(lambda x: host(x, jacobian=False)[0], shapes[0], u)

    @residual.defjvp
    def _jvp(primals, tangents):
        (u,), (du,) = primals, tangents
        r, J = jax.pure_callback(host, shapes, u)
        return r, J @ du

    host(u0)  # the start on the host: its errors (targets it cannot give) raise here, in words
    config = LMConfig(max_iterations=max_iterations, xtol=xtol, ftol=1e-6, gtol=1e-6)
    solve = levenberg_marquardt(lambda u, data: residual(u), [p.name for p in pars], config)
    result = jax.jit(solve)(jnp.asarray(u0), None, jnp.zeros(K))
    r, J = host(np.asarray(result.params))  # the point the fit ended at: the start or a step taken
    fitted = cache[tuple(np.round(np.asarray(result.params, float), 12))]
    u, centre, vecs = fitted["u"], fitted["centre"], fitted["vecs"]
    lm_params = {p.name: p.external(x) for p, x in zip(pars, u)}
    start_centre = cache[tuple(np.round(u0, 12))]["centre"]
    chi2, dof = float(np.sum(r**2)), K - n
    # The residuals' errors, correlated from draw to draw: the seeds' variances at the fitted point and its
    # steps, their correlation pooled over every point the fit ran.
    sigma = state["sigma"]
    every = np.concatenate([v["vecs"] for v in cache.values()])
    noise = objectives.scatter_covariance(problem.targets, vecs, S, pooled=every) / np.outer(sigma, sigma)
    slope, misfit, told = J, chi2, None
    if surface:
        at = np.concatenate([np.asarray(v["points"]) for v in cache.values()])
        means = _nanmean(every, axis=1)
        point_sd = np.sqrt(np.diag(objectives.seed_covariance(every)) / S + objectives.floors(problem.targets)**2)
        finite = np.isfinite(every)
        noise_dof = float(np.min(np.sum(np.maximum(np.sum(finite, axis=1) - 1, 0), axis=0)))
        rs = response_surface(at, means, point_sd, u, np.array([step * p.width() for p in pars]), noise_dof)
        told = dict(points=int(len(at)), lack_of_fit=rs["lack_of_fit"], limit=rs["limit"], used=False,
                    why=rs["why"])
        if rs["why"] is None:
            u_rs = surface_point(rs["intercept"], rs["slope"], ref, sigma, u, lo, hi)
            key = tuple(np.round(u_rs, 12))
            if key not in cache:
                u_rs = onto_bounds(u_rs)  # as the LM's points are; the seeds' members there
                cache[key] = dict(u=u_rs, vecs=ev.run([("surface", u_rs)]), J=None, points=[u_rs])
            mean_rs, r_rs = residuals(cache[key]["vecs"][0])  # as the LM's centres: a seed may be missing
            chi2_rs = float(np.sum(r_rs**2)) if np.all(np.isfinite(r_rs)) else math.inf
            worse = chi2 + SURFACE_WORSE * math.sqrt(2.0 * max(dof, 1))
            told.update(params={p.name: p.external(x) for p, x in zip(pars, cache[key]["u"])},
                        chi2=chi2_rs if math.isfinite(chi2_rs) else None)
            if not np.all(np.isfinite(mean_rs)):
                told.update(why=f"its point's members cannot give {_missing(cache[key]['vecs'], problem.targets)}")
            elif chi2_rs > worse:
                told.update(why=f"its point's members fit the data worse than the LM's best point's (chi^2 "
                                f"{chi2_rs:.3g} against {chi2:.3g}, more than {SURFACE_WORSE:g} sqrt(2 dof) above): "
                                "the plane does not describe the response between its points")
            else:
                u, vecs, centre, chi2 = cache[key]["u"], cache[key]["vecs"], mean_rs, chi2_rs
                slope = rs["slope"] / sigma[:, None]
                b = (ref - rs["intercept"]) / sigma - slope @ (u - fitted["u"])
                misfit = float(b @ b)  # the plane's chi^2 at its point: less chaos than one point's
                told.update(used=True)
    cov = _covariance(slope, noise, misfit)
    stderr, corr, log10 = _external_stderr(pars, u, cov)
    status = Status(int(result.status)).message
    return DrawFit("lm", {p.name: p.external(x) for p, x in zip(pars, u)}, stderr, corr, int(result.iterations),
                   len(ev.keys), time.perf_counter() - t0, ev.workers, chi2, dof, status, centre, ref,
                   state["sigma"], ev.hangup_share(u), ev.history, converged=bool(result.converged),
                   stderr_log10=log10, start_fitted=start_centre,
                   derivative=(f"{'central' if central else 'forward'} finite differences of {step:g} of each "
                               "parameter's bounds' width (on its scale), common random numbers, mean over the seeds"),
                   lm_params=lm_params, surface=told)


# The response surface's weights fall off as exp(-|d / (SURFACE_REACH h)|^2 / 2),
# d the distance from the LM's best point, h the forward step, per parameter.
SURFACE_REACH = 4.0
# Its answer is kept unless its own members' chi^2 exceeds the LM's best
# point's by more than this many standard deviations of a chi^2, sqrt(2 dof):
# a plane through points that chaos scatters widely can still miss the response.
SURFACE_WORSE = 2.0
# The surface is used unless its lack of fit is significant at this level: the
# mean square of its points' weighted residuals over their seed noise, against
# the F distribution of that ratio where the plane is right (its degrees of
# freedom over the noise's). A plane that does not fit its points (a curved,
# noise-free response) would trade the chaos for a bias.
SURFACE_LEVEL = 0.01


def response_surface(points: np.ndarray, means: np.ndarray, noise_sd: np.ndarray, centre: np.ndarray,
                     h: np.ndarray, noise_dof: float = math.inf) -> dict:
    """A plane m(u) = intercept + slope (u - centre) through the seeds' mean
    vectors ``means`` [P, K] at the ``points`` [P, n] (internal coordinates)
    a fit ran, by weighted least squares (weights by distance from
    ``centre``, :data:`SURFACE_REACH` steps ``h`` [n]); a point with a missing
    number is left out. The response surface of Box and Wilson (1951): each
    point's mean carries its own chaos, which a plane through many points
    averages, where the LM's best point is the one whose chaos happened to
    favour it.

    Returns dict(intercept [K], slope [K, n], lack_of_fit: the weighted mean
    square of the residuals over noise_sd [K] (a point mean's seed noise,
    estimated with ``noise_dof`` degrees of freedom) per degree of freedom,
    limit: the F distribution's 1 - :data:`SURFACE_LEVEL` quantile for it,
    why: None where the plane is usable, else the reason in words (too few
    points, points on a line, or a lack of fit above the limit))."""
    from scipy import stats

    P, n = points.shape
    ok = np.all(np.isfinite(means), axis=1)
    d = points[ok] - centre
    w = np.exp(-0.5 * np.sum((d / (SURFACE_REACH * h)) ** 2, axis=1))
    X = np.hstack([np.ones((len(d), 1)), d])
    root = np.sqrt(w)[:, None]
    out = dict(intercept=None, slope=None, lack_of_fit=math.nan, limit=math.nan, why=None)
    if len(d) < n + 2:
        out["why"] = f"{len(d)} points with every number, too few for a plane in {n} parameters and its lack of fit"
        return out
    coef, _, rank, _ = np.linalg.lstsq(X * root, means[ok] * root, rcond=None)
    if rank < n + 1:
        out["why"] = "the points lie on a line (no plane through them)"
        return out
    residual = (means[ok] - X @ coef) / np.where(noise_sd > 0, noise_sd, 1.0)
    dof = (float(np.sum(w)) - (n + 1)) * means.shape[1]
    lack = float(np.sum(w[:, None] * residual**2) / dof) if dof > 0 else math.inf
    q = 1.0 - SURFACE_LEVEL
    limit = (math.nan if dof <= 0 else float(stats.chi2.ppf(q, dof) / dof) if math.isinf(noise_dof)
             else float(stats.f.ppf(q, dof, noise_dof)))
    out.update(intercept=coef[0], slope=coef[1:].T, lack_of_fit=lack, limit=limit)
    if not lack <= limit:
        out["why"] = (f"its points scatter about it by {lack:.3g} times their seed noise (more than {limit:.3g}, "
                      f"significant at {SURFACE_LEVEL:g}): the response is not a plane here")
    return out


def surface_point(intercept: np.ndarray, slope: np.ndarray, reference: np.ndarray, sigma: np.ndarray,
                  centre: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """The point [n] of least weighted squares ((plane - reference) / sigma)
    of the plane of :func:`response_surface` within the bounds low..high [n],
    and along a direction the plane does not tilt in, at ``centre``: a ridge
    of 1e-6 of its largest singular value. It may lie beyond the points the
    plane went through: :func:`fit_lm` runs its members and keeps it only
    where they fit the data about as well as the LM's best point's."""
    from scipy.optimize import lsq_linear

    a = slope / sigma[:, None]
    b = (reference - intercept) / sigma
    n = a.shape[1]
    ridge = 1e-6 * max(float(np.linalg.norm(a, 2)), 1e-300)
    lo, hi = np.minimum(low - centre, 0.0), np.maximum(high - centre, 0.0)
    du = lsq_linear(np.vstack([a, ridge * np.eye(n)]), np.concatenate([b, np.zeros(n)]),
                    bounds=(lo, hi + 1e-300 * (hi <= lo)), method="bvls").x
    return np.clip(centre + du, low, high)


def sweep(problem: Problem, points: int = 5, *, on_progress=None) -> DrawFit:
    """The grid of ``points`` values per parameter (evenly on its scale, bounds
    included), every point with every seed, in one ensemble.

    The weights come from the seed scatter pooled over the grid; the best
    point is the grid's least chi^2. Standard errors: each parameter's
    profile (least chi^2 over the others at each of its values) is fitted by
    a parabola through its least value and neighbours, and the stderr is
    where it rises by 1; a profile that does not rise within the grid gives
    the grid's width.
    """
    t0 = time.perf_counter()
    pars = problem.parameters
    n, S = len(pars), len(problem.seeds)
    if S < 2:
        raise CalibrationInputError("the weights come from the scatter between seeds: give at least two seeds")
    axes = [np.linspace(p.internal(p.low), p.internal(p.high), points) for p in pars]
    mesh = np.array(np.meshgrid(*axes, indexing="ij")).reshape(n, -1).T
    ev = Evaluator(problem, on_progress)
    vecs = ev.run([("grid", u) for u in mesh])
    ref = problem.reference()
    finite = np.all(np.isfinite(vecs), axis=(1, 2))
    if not finite.any():
        raise CalibrationInputError(f"no grid point gives {_missing(vecs, problem.targets)} (for a relative "
                                    "target: the column must reach the top; raise --max-draws)")
    sigma = objectives.scatter_sigma(problem.targets, vecs[finite], S)
    chi2 = _chi2(vecs, ref, sigma, np.diag(objectives.seed_covariance(vecs[finite])))
    best = int(np.argmin(chi2))
    grid_chi2 = chi2.reshape([points] * n)
    stderr_u = np.zeros(n)
    for k in range(n):
        profile = np.min(np.moveaxis(grid_chi2, k, 0).reshape(points, -1), axis=1)
        stderr_u[k] = _profile_stderr(axes[k], profile, pars[k].width())
    cov = np.diag(stderr_u**2)
    stderr, corr, log10 = _external_stderr(pars, mesh[best], cov)
    return DrawFit("sweep", ev.values(mesh[best]), stderr, corr, 1, len(ev.keys), time.perf_counter() - t0,
                   ev.workers, float(chi2[best]), ref.size - n, f"grid of {points}^{n} points",
                   np.nanmean(vecs[best], axis=0), ref, sigma, ev.hangup_share(mesh[best]), ev.history,
                   grid=dict(axes=[a.tolist() for a in axes], chi2=grid_chi2.tolist()), stderr_log10=log10)


def _profile_stderr(x: np.ndarray, profile: np.ndarray, width: float) -> float:
    """Where a parabola through the profile's least point and its neighbours rises by 1 above its least value."""
    finite = np.isfinite(profile)
    if finite.sum() < 3:
        return width
    i = int(np.argmin(np.where(finite, profile, np.inf)))
    idx = [j for j in (i - 1, i, i + 1) if 0 <= j < len(x) and finite[j]]
    if len(idx) < 3:
        idx = list(np.argsort(np.where(finite, np.abs(np.arange(len(x)) - i), np.inf))[:3])
    a = np.polyfit(x[idx], profile[idx], 2)[0]
    return float(min(width, 1.0 / math.sqrt(a))) if a > 0 else width
