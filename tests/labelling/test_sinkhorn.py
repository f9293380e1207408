"""The log-domain Sinkhorn solver against a float64 NumPy reference and ott-jax."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from otpipe.labelling.costs import COSTS, cosine, euclidean, get_cost, sqeuclidean
from otpipe.labelling.sinkhorn import DEFAULT_THRESHOLD, Sinkhorn, transport_plan
from tests.labelling.references import reference_plan, walk

EPS = 0.01


@functools.cache
def jitted(solver: Sinkhorn):
    """One compiled function per solver setting (and shape), shared by the tests."""
    return jax.jit(lambda C, a, b: solver(C, a, b, EPS))


def solve(C, threshold=DEFAULT_THRESHOLD, max_iterations=10_000, a=None, b=None, **kw):
    n, m = C.shape
    a = np.full(n, 1 / n, np.float32) if a is None else a
    b = np.full(m, 1 / m, np.float32) if b is None else b
    out = jitted(Sinkhorn(threshold=threshold, max_iterations=max_iterations, **kw))(C, a, b)
    return out, np.asarray(transport_plan(jnp.asarray(C), out, EPS), np.float64)


def test_costs_match_their_formulas():
    x, y = walk(7, 4, 0), walk(5, 4, 1)
    x[0] = 0.0  # a zero vector: cosine distance 1 thanks to the ridge, not NaN
    x64, y64 = x.astype(np.float64), y.astype(np.float64)
    cos = 1 - x64 @ y64.T / (np.linalg.norm(x64, axis=1)[:, None] * np.linalg.norm(y64, axis=1)[None] + 1e-8)
    sq = ((x64[:, None] - y64[None]) ** 2).sum(-1)
    np.testing.assert_allclose(cosine(x, y), cos, atol=1e-6)
    np.testing.assert_allclose(cosine(x, y)[0], 1.0, atol=1e-7)
    np.testing.assert_allclose(sqeuclidean(x, y), sq, rtol=1e-5)
    np.testing.assert_allclose(euclidean(x, y), np.sqrt(sq), rtol=1e-5)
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
    C = np.asarray(cosine(x, y))
    _, P = solve(C)
    xp = np.concatenate([x, np.zeros((3, 5), np.float32)])  # zero atoms: cosine cost 1 with everything
    yp = np.concatenate([y, 5 * np.ones((8, 5), np.float32)])
    a = np.r_[np.full(17, 1 / 17), np.zeros(3)].astype(np.float32)
    b = np.r_[np.full(40, 1 / 40), np.zeros(8)].astype(np.float32)
    _, Pp = solve(np.asarray(cosine(xp, yp)), a=a, b=b)
    assert np.all(Pp[17:] == 0) and np.all(Pp[:, 40:] == 0) and np.isfinite(Pp).all()
    np.testing.assert_allclose(Pp[:17, :40], P, atol=1e-6 * P.max() + 1e-9)


def gaussian(T, d, seed):
    """Unstructured clouds: at epsilon 0.01 Sinkhorn needs thousands of iterations on them."""
    return np.random.default_rng(seed).normal(size=(T, d)).astype(np.float32)


def test_fixed_budget_runs_exactly_and_still_reports_convergence():
    C = np.asarray(cosine(gaussian(17, 5, 2), gaussian(40, 5, 3)))
    out, _ = solve(C, threshold=None, max_iterations=37, check_every=10)
    assert int(out.iterations) == 37  # not rounded to the check interval
    assert not bool(out.converged) and float(out.marginal_error) > DEFAULT_THRESHOLD
    out, _ = solve(C, threshold=None, max_iterations=3000)
    assert int(out.iterations) == 3000 and bool(out.converged)  # judged against the default threshold


def test_matches_ott_jax_after_100_iterations():
    """The reference OTR runs ott-jax's Sinkhorn for 100 iterations: same start, same order."""
    from ott.geometry import costs, pointcloud
    from ott.problems.linear import linear_problem
    from ott.solvers.linear import sinkhorn

    x, y = gaussian(17, 5, 4), gaussian(40, 5, 5)
    geom = pointcloud.PointCloud(jnp.asarray(x), jnp.asarray(y), cost_fn=costs.Cosine(), epsilon=EPS)
    ott_out = sinkhorn.Sinkhorn(threshold=-1.0, max_iterations=100)(linear_problem.LinearProblem(geom))
    ours, P = solve(np.asarray(cosine(x, y)), threshold=None, max_iterations=100)
    assert not bool(ours.converged)  # far from converged after 100 iterations: the point is to match
    ott_P = np.asarray(ott_out.matrix)
    assert np.abs(P - ott_P).max() < 1e-4 * ott_P.max()
    np.testing.assert_allclose(float(ours.marginal_error), float(ott_out.errors[-1]), rtol=1e-3)


def test_unreachable_threshold_stops_on_stagnation_not_at_the_cap():
    C = np.asarray(cosine(walk(17, 5, 6), walk(40, 5, 7)))
    out, _ = solve(C, threshold=1e-12, max_iterations=100_000, patience=5)
    assert not bool(out.converged) and int(out.iterations) < 100_000
    assert float(out.marginal_error) < 1e-5  # it did get to the float32 floor


def test_far_apart_and_large_costs_stay_finite():
    x = walk(17, 2, 8)
    y = walk(40, 2, 9) + np.float32(1000.0)
    C = np.asarray(euclidean(x, y))  # C / epsilon ~ 1e5: the kernel underflows, the log domain does not
    out, P = solve(C)
    assert bool(out.converged) and np.isfinite(P).all()
    np.testing.assert_allclose(P.sum(1), 1 / 17, rtol=1e-4)


def test_vmapped_batch_reports_per_problem_iterations():
    Cs = np.stack([np.asarray(cosine(walk(17, 3, s), walk(40, 3, s + 50))) for s in range(3)])
    Cs[1] = 1.0  # constant cost: converged after the first check
    a, b = np.full(17, 1 / 17, np.float32), np.full(40, 1 / 40, np.float32)
    outs = jax.jit(jax.vmap(lambda C: Sinkhorn()(C, a, b, EPS)))(Cs)
    singles = [jitted(Sinkhorn())(C, a, b) for C in Cs]
    assert int(outs.iterations[1]) == 10
    for k, single in enumerate(singles):
        assert int(outs.iterations[k]) == int(single.iterations)
        np.testing.assert_allclose(outs.f[k], single.f, atol=1e-6)


def test_rejects_bad_settings():
    with pytest.raises(ValueError):
        Sinkhorn(threshold=0.0)
    with pytest.raises(ValueError):
        Sinkhorn(max_iterations=0)
