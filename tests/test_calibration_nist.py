"""The Levenberg-Marquardt solver on NIST's StRD nonlinear regression suite.

27 problems with certified answers, each from NIST's two starts (`nist_strd`),
54 solves, by the JAX LM (default `LMConfig`) and by MINPACK
(`calibration.lm.fit_minpack`) with the same budget of evaluations. A solve
*solves* a problem when it reaches the certified parameters to 4 significant
digits or the certified residual sum of squares to 1e-6 relative. The tests:
the transcription reproduces NIST's certified RSS; the JAX LM solves every
problem MINPACK solves (it solves all 54, MINPACK 53); no solve that ends above
the certified minimum reports convergence.

To compile few programs, the problems with the same number of parameters run
as one compiled program over rows (`jax.lax.map`, so that each row is an
unbatched solve): each row's residual picks its model by index
(`jax.lax.switch`) and its data are padded with rows of weight 0, which add
exact zeros to the residuals and the Jacobian. `benchmarks/nist_strd.py`
solves each problem on its own and prints the table (``docs/lm_nist.md``).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import calibration  # noqa: F401  (float64)
import nist_strd as strd
from calibration import lm

# One worker builds this module's module-scoped fixtures (pyproject's --dist loadgroup).
pytestmark = pytest.mark.xdist_group("calibration_nist")

BUDGET = lm.LMConfig().max_iterations  # evaluations, for both solvers
RUNS = [(problem.name, start) for problem in strd.PROBLEMS for start in (1, 2)]


def solved(problem: strd.Problem, params, rss) -> bool:
    """Certified parameters to 4 significant digits, or certified RSS to 1e-6."""
    params = np.asarray(params)
    close = np.all(np.abs(params - problem.certified) <= 1e-4 * np.abs(problem.certified))
    return bool(close or abs(float(rss) - problem.certified_rss) <= 1e-6 * problem.certified_rss)


def _batch(problems):
    """(residual, data rows) for problems with one parameter count, padded to one size."""
    rows = max(problem.x.shape[0] for problem in problems)

    def branch(problem):
        if problem.x.ndim == 2:
            return problem.model
        return lambda b, x: problem.model(b, x[:, 0])

    branches = [branch(problem) for problem in problems]

    def residual(b, data):
        index, x, observed, weight = data
        return weight * (jax.lax.switch(index, branches, b, x) - observed)

    def padded(problem):
        m = problem.x.shape[0]
        x = problem.x.reshape(m, -1)
        x = np.concatenate([x, np.repeat(x[:1], rows - m, axis=0)])
        x = np.concatenate([x, np.zeros((rows, 2 - x.shape[1]))], axis=1)
        observed = np.concatenate([problem.observed, np.zeros(rows - m)])
        weight = np.concatenate([np.ones(m), np.zeros(rows - m)])
        return x, observed, weight

    data = [(np.int32(i),) + padded(problem) for i, problem in enumerate(problems)]
    return residual, data


@pytest.fixture(scope="module")
def groups():
    """[(residual, [(problem, padded data)])], one entry per parameter count."""
    by_count = {}
    for problem in strd.PROBLEMS:
        by_count.setdefault(problem.certified.size, []).append(problem)
    return [(residual, list(zip(problems, data)))
            for problems in by_count.values() for residual, data in [_batch(problems)]]


def _stack(rows):
    return tuple(np.stack(leaves) for leaves in zip(*rows))


@pytest.fixture(scope="module")
def certified_rss(groups):
    """{name: RSS at the certified parameters}, through the padded batches."""
    out = {}
    for residual, members in groups:
        rss = jax.jit(jax.vmap(lambda b, d: jnp.sum(residual(b, d)**2)))(
            np.stack([problem.certified for problem, _ in members]), _stack(d for _, d in members))
        out.update((problem.name, float(value)) for (problem, _), value in zip(members, rss))
    return out


@pytest.fixture(scope="module")
def runs(groups):
    """{(name, start): (JAX LM result, MINPACK result)} for all 54 solves."""
    out = {}
    for residual, members in groups:
        # Both starts of every problem of the group, one row each.
        rows = [(problem, start, d) for problem, d in members for start in (1, 2)]
        starts = np.stack([problem.starts[start - 1] for problem, start, _ in rows])
        stacked = _stack(d for _, _, d in rows)
        solve = lm.levenberg_marquardt(residual)
        each = lm.CompiledSolve(lambda *rows: jax.lax.map(lambda row: solve(*row), rows))
        batch = lm.fit(each, starts, stacked, stacked[2])
        for k, (problem, start, d) in enumerate(rows):
            ours = jax.tree_util.tree_map(lambda leaf: leaf[k], batch)
            minpack = lm.fit_minpack(residual, problem.starts[start - 1], d, d[2],
                                     max_nfev=BUDGET)
            out[problem.name, start] = ours, minpack
    return out


@pytest.mark.parametrize("problem", strd.PROBLEMS, ids=lambda p: p.name)
def test_certified_parameters_give_the_certified_rss(certified_rss, problem):
    """The transcription check: NIST's certified parameters, on the transcribed
    data, give NIST's certified residual sum of squares (in float64, through
    the padded batches the solves run in)."""
    assert problem.starts.shape == (2, problem.certified.size)
    assert problem.x.shape[0] == problem.observed.size
    rss = certified_rss[problem.name]
    if problem.name != "Lanczos1":
        assert rss == pytest.approx(problem.certified_rss, rel=1e-6)
        return
    # Lanczos1's certified RSS, 1.4e-25, is below what the certified values'
    # 11 printed digits resolve (their rounding alone gives ~4e-21). Its data
    # were generated from NIST's f(x) = 0.0951 e^-x + 0.8607 e^-3x + 1.5576 e^-5x
    # and printed to 13 digits: they are that function to half a unit in the
    # 13th digit.
    assert rss < 1e-20
    generating = np.array([0.0951, 1.0, 0.8607, 3.0, 1.5576, 5.0])
    r = np.asarray(problem.residual(jnp.asarray(generating), problem.data))
    assert np.max(np.abs(r)) <= 5e-13


@pytest.mark.parametrize("name, start", RUNS)
def test_jax_lm_solves_what_minpack_solves(runs, name, start):
    problem = strd.BY_NAME[name]
    ours, minpack = runs[name, start]
    if solved(problem, minpack.params, minpack.ssr):
        assert solved(problem, ours.params, ours.ssr), (
            lm.Status(int(ours.status)).message, float(ours.ssr) / problem.certified_rss)


def test_jax_lm_solves_all_54_and_minpack_53(runs):
    """The standing of docs/lm_nist.md: MINPACK's one miss is BoxBOD's first
    start, where it reports convergence on the plateau exp(-b2 x) ~ 0."""
    ours = {run for run, (result, _) in runs.items()
            if solved(strd.BY_NAME[run[0]], result.params, result.ssr)}
    theirs = {run for run, (_, result) in runs.items()
              if solved(strd.BY_NAME[run[0]], result.params, result.ssr)}
    assert ours == set(runs)
    assert set(runs) - theirs == {("BoxBOD", 1)}


@pytest.mark.parametrize("name, start", RUNS)
def test_no_stop_above_the_minimum_is_reported_converged(runs, name, start):
    problem = strd.BY_NAME[name]
    ours, _ = runs[name, start]
    if float(ours.ssr) > (1 + 1e-4) * problem.certified_rss:
        assert not bool(ours.converged), lm.Status(int(ours.status)).message
    assert int(ours.iterations) <= BUDGET


def test_a_radius_that_collapses_on_a_plateau_is_stalled_not_converged(runs):
    """BoxBOD from (1, 1) with MINPACK's first radius, 100 |D b|: the first step
    throws b2 to ~111, where exp(-b2 x) underflows the b2 column to 1e-46 of
    its size, and the radius then collapses at 8.4 times the certified RSS.
    MINPACK reports that as converged; this solver reports it as stalled."""
    problem = strd.BY_NAME["BoxBOD"]
    solve = jax.jit(lm.levenberg_marquardt(problem.residual, config=lm.LMConfig(step_bound=100.0)))
    result = solve(jnp.asarray(problem.starts[0]), problem.data, jnp.asarray(problem.observed))
    assert float(result.ssr) > 8 * problem.certified_rss
    assert int(result.status) == lm.STALLED and not bool(result.converged)
    _, minpack = runs["BoxBOD", 1]
    assert float(minpack.ssr) > 8 * problem.certified_rss and bool(minpack.converged)
