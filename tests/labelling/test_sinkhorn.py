"""The reference solver (ott-jax's Sinkhorn behind the labeller's call) against float64 and raw ott-jax."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from benchmarks.exact_ot import cost64
from otpipe.labelling.costs import COSTS, cosine, euclidean, get_cost, sqeuclidean
from otpipe.labelling.sinkhorn import DEFAULT_THRESHOLD, Sinkhorn, transport_plan
from tests.helpers import EPS, gaussian, reference_plan, walk


@functools.cache
def jitted(solver: Sinkhorn):
    """One compiled function per solver setting (and shape), shared by the tests."""
    return jax.jit(lambda C, a, b: solver(C, a, b, EPS))


def uniform(n):
    return np.full(n, 1 / n, np.float32)


def solve(C, threshold=DEFAULT_THRESHOLD, max_iterations=10_000, a=None, b=None, **kw):
    n, m = C.shape
    a = uniform(n) if a is None else a
    b = uniform(m) if b is None else b
    out = jitted(Sinkhorn(threshold=threshold, max_iterations=max_iterations, **kw))(C, a, b)
    return out, np.asarray(transport_plan(jnp.asarray(C), out, EPS), np.float64)


def raw_ott_jax(C, iterations, threshold=-1.0):
    """ott-jax itself on the cost as given, from its own start (f = g = 0)."""
    from ott.geometry import geometry
    from ott.problems.linear import linear_problem
    from ott.solvers.linear import sinkhorn

    geom = geometry.Geometry(cost_matrix=jnp.asarray(C), epsilon=EPS)
    return sinkhorn.Sinkhorn(threshold=threshold, max_iterations=iterations)(linear_problem.LinearProblem(geom))


def test_costs_match_their_formulas():
    x, y = walk(7, 4, 0), walk(5, 4, 1)
    x[0] = 0.0  # a zero vector: cosine distance 1 thanks to the ridge, not NaN
    np.testing.assert_allclose(cosine(x, y), cost64(x, y, "cosine"), atol=1e-6)
    np.testing.assert_allclose(cosine(x, y)[0], 1.0, atol=1e-7)
    np.testing.assert_allclose(sqeuclidean(x, y), cost64(x, y, "sqeuclidean"), rtol=1e-5)
    np.testing.assert_allclose(euclidean(x, y), cost64(x, y, "euclidean"), rtol=1e-5)
    assert np.all(np.asarray(euclidean(x, x)).diagonal() == 0)  # no |x|^2 + |y|^2 - 2xy cancellation
    assert set(COSTS) == {"cosine", "euclidean", "sqeuclidean"} and get_cost(cosine) is cosine
    with pytest.raises(ValueError, match="unknown cost"):
        get_cost("manhattan")


@pytest.mark.parametrize("n, m", [(1, 9), (17, 40), (100, 60)])
def test_plan_matches_float64_reference_and_marginals(n, m):
    C = np.asarray(cosine(walk(n, 5, n), walk(m, 5, m + 1)))
    out, P = solve(C)
    assert bool(out.converged) and float(out.marginal_error) <= DEFAULT_THRESHOLD
    np.testing.assert_allclose(P.sum(1), 1 / n, rtol=1e-4)
    assert np.abs(P.sum(0) - 1 / m).sum() < 1e-5
    ref = reference_plan(C)
    assert np.abs(P - ref).max() < 1e-3 * ref.max()


def test_zero_weight_padding_leaves_the_plan_unchanged():
    x, y = walk(17, 5, 0), walk(40, 5, 1)
    _, P = solve(np.asarray(cosine(x, y)))
    xp = np.concatenate([x, np.zeros((3, 5), np.float32)])  # zero atoms: cosine cost 1 with everything
    yp = np.concatenate([y, 5 * np.ones((8, 5), np.float32)])
    a = np.r_[uniform(17), np.zeros(3)].astype(np.float32)
    b = np.r_[uniform(40), np.zeros(8)].astype(np.float32)
    out, Pp = solve(np.asarray(cosine(xp, yp)), a=a, b=b)
    assert np.all(Pp[17:] == 0) and np.all(Pp[:, 40:] == 0) and np.isfinite(Pp).all()
    assert np.all(np.isneginf(np.asarray(out.f_reduced)[17:])) and np.all(np.isneginf(np.asarray(out.g_reduced)[40:]))
    np.testing.assert_allclose(Pp[:17, :40], P, atol=1e-6 * P.max() + 1e-9)


def test_fixed_budget_runs_exactly_and_still_reports_convergence():
    C = np.asarray(cosine(gaussian(17, 5, 2), gaussian(40, 5, 3)))
    out, _ = solve(C, threshold=None, max_iterations=37, check_every=10)
    assert int(out.iterations) == 37  # not rounded to the check interval
    assert not bool(out.converged) and float(out.marginal_error) > DEFAULT_THRESHOLD
    out, _ = solve(C, threshold=None, max_iterations=3000)
    assert int(out.iterations) == 3000 and bool(out.converged)  # judged against the default threshold


def test_100_iterations_are_ott_jax_and_the_float64_iterations():
    """The reference OTR runs ott-jax for 100 iterations: the reduced form must not change them."""
    C = np.asarray(cosine(gaussian(17, 5, 4), gaussian(40, 5, 5)))
    ours, P = solve(C, threshold=None, max_iterations=100)
    assert not bool(ours.converged)  # far from converged after 100 iterations: the point is to match
    ott = raw_ott_jax(C, 100)
    ott_P = np.asarray(ott.matrix)
    assert np.abs(P - ott_P).max() < 1e-4 * ott_P.max()
    np.testing.assert_allclose(float(ours.marginal_error), float(ott.errors[-1]), rtol=1e-3)
    ref = reference_plan(C, iterations=100)  # float64, f = 0, g then f
    assert np.abs(P - ref).max() < 1e-4 * ref.max()


def test_large_costs_converge_where_raw_ott_jax_stalls():
    """At C / epsilon ~ 1e5 float32 potentials of the raw cost cannot resolve the plan; the reduced ones can."""
    x, y = walk(17, 2, 8), walk(40, 2, 9) + np.float32(1000.0)
    C = np.asarray(euclidean(x, y))
    out, P = solve(C)
    assert bool(out.converged) and np.isfinite(P).all()
    np.testing.assert_allclose(P.sum(1), 1 / 17, rtol=1e-4)
    assert float(raw_ott_jax(C, 300).errors[-1]) > 100 * DEFAULT_THRESHOLD


def test_unreachable_threshold_runs_to_the_cap_in_whole_blocks():
    C = np.asarray(cosine(walk(17, 5, 6), walk(40, 5, 7)))
    out, _ = solve(C, threshold=1e-12, max_iterations=37, check_every=10)
    assert int(out.iterations) == 40 and not bool(out.converged)  # ott-jax runs blocks of check_every
    assert float(out.marginal_error) < 1e-5  # it did get to the float32 floor


def test_vmapped_batch_reports_per_problem_iterations():
    Cs = np.stack([np.asarray(cosine(walk(17, 3, s), walk(40, 3, s + 50))) for s in range(3)])
    Cs[1] = 1.0  # constant cost: converged after the first check
    a, b = uniform(17), uniform(40)
    outs = jax.jit(jax.vmap(lambda C: Sinkhorn()(C, a, b, EPS)))(Cs)
    singles = [jitted(Sinkhorn())(C, a, b) for C in Cs]
    assert int(outs.iterations[1]) == 10  # its own count, not the batch's largest
    for k, single in enumerate(singles):
        # The batched program may sum in another order, and a solve that crosses the
        # threshold near a check can then stop one check (10 iterations) earlier or later.
        assert abs(int(outs.iterations[k]) - int(single.iterations)) <= 10 and bool(outs.converged[k])
        np.testing.assert_allclose(outs.f[k], single.f, atol=1e-6)


def test_rejects_bad_settings():
    for bad in ({"threshold": 0.0}, {"max_iterations": 0}, {"check_every": 0}):
        with pytest.raises(ValueError):
            Sinkhorn(**bad)
    assert hash(Sinkhorn()) == hash(Sinkhorn())  # a static jit argument
