"""otpipe's solver (Anderson-accelerated, kernel domain) end to end, against float64 references, on hard inputs.

Its pieces have their own tests: test_kernel_step.py, test_anderson.py, test_loop.py.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from benchmarks.exact_ot import exp_rewards64, max_relative_error, step_costs64
from otpipe.labelling.costs import cosine, euclidean
from otpipe.labelling.ot import OTConfig, bucket_length, ot_label
from otpipe.labelling.sinkhorn import DEFAULT_THRESHOLD, AndersonSinkhorn, Sinkhorn, transport_plan
from tests.helpers import assert_close, gaussian, reference_rewards, walk

EPS = 0.01
D = 5


@functools.cache
def jitted(solver):
    return jax.jit(lambda C, a, b: solver(C, a, b, EPS))


def solve(C, solver=AndersonSinkhorn(), a=None, b=None):
    n, m = C.shape
    a = np.full(n, 1 / n, np.float32) if a is None else a
    b = np.full(m, 1 / m, np.float32) if b is None else b
    out = jitted(solver)(C, a, b)
    return out, np.asarray(transport_plan(jnp.asarray(C), out, EPS), np.float64)


def fast_label(episodes, experts, **kw):
    result = ot_label(episodes, experts, algorithm="anderson", **kw)
    assert result.all_converged, result.marginal_error
    return result


# ------------------------------------------------------------------------- accuracy


@pytest.mark.parametrize("n, m", [(1, 60), (17, 60), (100, 60), (300, 400)])
def test_rewards_match_float64_reference(n, m):
    episode, expert = walk(n, seed=n), walk(m, seed=m + 1)
    result = fast_label([episode], [expert])
    assert (result.marginal_error <= DEFAULT_THRESHOLD).all()
    assert_close(result.rewards[0], reference_rewards(episode, [expert])[0], what=f"{n}x{m}")


def test_unstructured_clouds_converge_in_far_fewer_iterations_than_sinkhorn():
    C = np.asarray(cosine(gaussian(100, D, seed=1), gaussian(120, D, seed=2)))
    fast, P = solve(C)
    slow, P_slow = solve(C, Sinkhorn())
    assert bool(fast.converged) and bool(slow.converged)
    assert int(fast.iterations) * 5 < int(slow.iterations)
    np.testing.assert_allclose(P.sum(1), 1 / 100, rtol=1e-4)  # rows exact
    # The solver tests its threshold on float32 sums; this float64 plan, rebuilt from its
    # potentials, differs from them by float32 rounding (1.036e-6 on one machine's XLA, under
    # 1e-6 on another's), so the check allows a tenth of the threshold for it.
    assert np.abs(P.sum(0) - 1 / 120).sum() <= 1.1 * DEFAULT_THRESHOLD
    assert np.abs(P - P_slow).max() < 1e-3 * P_slow.max()


def _adversarial():
    base = walk(17, seed=3)
    zeros = base.copy()
    zeros[[0, 5, 6]] = 0.0
    direction = np.linspace(1.0, 2.0, D)
    return {
        # costs near 2: the clouds point in opposite directions (exp(-C / eps) ~ 1e-87)
        "opposite": ([walk(17, seed=4, offset=100 * direction)], [walk(60, seed=5, offset=-100 * direction)]),
        # costs near 1: orthogonal clouds
        "orthogonal": ([walk(17, seed=6, offset=50 * np.eye(D)[0])], [walk(60, seed=7, offset=50 * np.eye(D)[1])]),
        "identical": ([walk(60, seed=8)], [walk(60, seed=8)]),
        "zero-vectors": (
            [zeros, np.zeros((17, D), np.float32)],
            [np.concatenate([np.zeros((4, D)), walk(56, seed=9)])],
        ),
        "single-step": ([walk(1, seed=10)], [walk(60, seed=11)]),
        "single-step-expert": ([walk(40, seed=12)], [walk(1, seed=13)]),
        "3-vs-500": ([walk(3, seed=14)], [walk(500, seed=15)]),
        "500-vs-3": ([walk(500, seed=16)], [walk(3, seed=17)]),
        "constant": ([np.tile(base[:1], (17, 1))], [np.tile(walk(1, seed=18), (60, 1))]),
        "constant-episode": ([np.tile(base[:1], (17, 1))], [walk(60, seed=19)]),
    }


@pytest.mark.parametrize("case", sorted(_adversarial()))
def test_adversarial_inputs_match_float64_reference(case):
    episodes, experts = _adversarial()[case]
    episodes = [np.asarray(e, np.float32) for e in episodes]
    experts = [np.asarray(e, np.float32) for e in experts]
    result = fast_label(episodes, experts)
    for episode, rewards in zip(episodes, result.rewards):
        assert np.isfinite(rewards).all()
        assert_close(rewards, reference_rewards(episode, experts)[0], what=case)
    if case == "identical":
        assert result.rewards[0].min() > 0.98 * 5.0  # every step matched (mostly) to itself
    if case.startswith("constant"):
        np.testing.assert_allclose(result.rewards[0], result.rewards[0][0], rtol=1e-5)


def test_hopper_episode_against_an_expert_within_1e_3_at_threshold_1e_4(tmp_path):
    """Real hopper states (shipped expert policy) against the converged float64 plan."""
    from otpipe.data.generate import make_dataset

    dataset = make_dataset("hopper-expert", tmp_path / "hopper", transitions=1600, seed=0)
    _, starts, lengths = dataset.episode_bounds()
    obs = dataset.column("observation").astype(np.float32)
    expert, episode = obs[starts[0] : starts[0] + lengths[0]], obs[starts[1] : starts[1] + lengths[1]][:600]
    exact, info = step_costs64(episode, expert)
    assert info["converged"] and info["marginal_error"] <= 1e-10
    result = fast_label([episode], [expert], threshold=1e-4)
    assert max_relative_error(result.rewards[0], exp_rewards64(exact, obs.shape[1])) < 1e-3
    assert (result.iterations < 300).all()


# ------------------------------------------------------- reports, budgets, guards


def test_non_convergence_is_reported():
    C = np.asarray(cosine(gaussian(60, D, seed=20), gaussian(80, D, seed=21)))
    out, _ = solve(C, AndersonSinkhorn(max_iterations=3))
    assert int(out.iterations) == 3 and not bool(out.converged)
    assert float(out.marginal_error) > DEFAULT_THRESHOLD
    # Through the labeller: reported per episode, and warned about by ot_rewards.
    result = ot_label([gaussian(60, D, seed=20)], [gaussian(80, D, seed=21)], max_iterations=3, check_every=1)
    assert not result.all_converged and result.not_converged.tolist() == [0]


def test_unreachable_threshold_stops_on_stagnation_not_at_the_cap():
    C = np.asarray(cosine(walk(40, seed=22), walk(60, seed=23)))
    out, _ = solve(C, AndersonSinkhorn(threshold=1e-13, max_iterations=100_000, patience=30))
    assert not bool(out.converged) and int(out.iterations) < 100_000
    assert float(out.marginal_error) < 1e-5  # it did reach the float32 floor first


def test_fixed_budget_runs_exactly_and_reports_against_the_default_threshold():
    C = np.asarray(cosine(gaussian(17, D, seed=24), gaussian(40, D, seed=25)))
    out, _ = solve(C, AndersonSinkhorn(threshold=None, max_iterations=7))
    assert int(out.iterations) == 7
    assert bool(out.converged) == (float(out.marginal_error) <= DEFAULT_THRESHOLD)
    out, _ = solve(C, AndersonSinkhorn(threshold=None, max_iterations=300))
    assert int(out.iterations) == 300 and bool(out.converged)


def test_check_every_rounds_the_count_up():
    C = np.asarray(cosine(walk(30, seed=26), walk(50, seed=27)))
    every, _ = solve(C, AndersonSinkhorn(check_every=1))
    tenth, _ = solve(C, AndersonSinkhorn(check_every=10))
    assert int(tenth.iterations) % 10 == 0
    assert int(every.iterations) <= int(tenth.iterations) < int(every.iterations) + 10


def test_padding_leaves_the_plan_unchanged():
    x, y = walk(17, seed=28), walk(40, seed=29)
    _, P = solve(np.asarray(cosine(x, y)))
    xp = np.concatenate([x, np.zeros((3, D), np.float32)])
    yp = np.concatenate([y, 5 * np.ones((8, D), np.float32)])
    a = np.r_[np.full(17, 1 / 17), np.zeros(3)].astype(np.float32)
    b = np.r_[np.full(40, 1 / 40), np.zeros(8)].astype(np.float32)
    out, Pp = solve(np.asarray(cosine(xp, yp)), a=a, b=b)
    assert np.all(Pp[17:] == 0) and np.all(Pp[:, 40:] == 0) and np.isfinite(Pp).all()
    assert np.all(np.isneginf(np.asarray(out.f_reduced)[17:])) and np.all(np.isneginf(np.asarray(out.g_reduced)[40:]))
    np.testing.assert_allclose(Pp[:17, :40], P, atol=1e-4 * P.max())


def test_absorption_keeps_the_solution():
    """Forcing frequent absorptions (kernel rebuilds) must not change the converged plan."""
    C = np.asarray(cosine(walk(60, seed=30), walk(80, seed=31)))
    plain, P = solve(C)
    absorbing, P_abs = solve(C, AndersonSinkhorn(absorb_at=2.0))
    assert bool(plain.converged) and bool(absorbing.converged)
    assert np.abs(P - P_abs).max() < 1e-3 * P.max()
    assert np.abs(np.asarray(absorbing.row_shift) - np.asarray(plain.row_shift)).max() > 0  # it did absorb


def test_huge_costs_stay_finite():
    x, y = walk(17, 2, seed=32), walk(40, 2, seed=33) + np.float32(1000.0)
    out, P = solve(np.asarray(euclidean(x, y)))  # C / epsilon ~ 1e5
    assert bool(out.converged) and np.isfinite(P).all()
    np.testing.assert_allclose(P.sum(1), 1 / 17, rtol=1e-4)


def test_vmapped_batch_matches_single_solves():
    Cs = np.stack([np.asarray(cosine(walk(17, 3, s), walk(40, 3, s + 50))) for s in range(3)])
    Cs[1] = 1.0  # constant cost: exact after the first step
    a, b = np.full(17, 1 / 17, np.float32), np.full(40, 1 / 40, np.float32)
    solver = AndersonSinkhorn()
    outs = jax.jit(jax.vmap(lambda C: solver(C, a, b, EPS)))(Cs)
    assert int(outs.iterations[1]) == 1 and bool(outs.converged.all())
    for k in range(3):
        single = jitted(solver)(Cs[k], a, b)
        assert int(outs.iterations[k]) == int(single.iterations)
        np.testing.assert_allclose(outs.g_reduced[k], single.g_reduced, atol=1e-5)


# ------------------------------------------------------------------- labeller wiring


def test_the_labeller_picks_the_solver():
    assert isinstance(OTConfig().solver(), AndersonSinkhorn)
    assert isinstance(OTConfig.reference().solver(), Sinkhorn)  # a fixed budget reproduces ott-jax
    assert isinstance(OTConfig(algorithm="sinkhorn").solver(), Sinkhorn)
    assert isinstance(OTConfig(threshold=None, algorithm="anderson").solver(), AndersonSinkhorn)
    # Each solver's own check_every unless the config names one: Anderson's error comes free.
    assert OTConfig(threshold=1e-4).solver() == AndersonSinkhorn(threshold=1e-4, max_iterations=10_000, check_every=1)
    assert OTConfig(algorithm="sinkhorn").solver().check_every == 10
    assert OTConfig(threshold=1e-4, check_every=5).solver().check_every == 5
    with pytest.raises(ValueError, match="algorithm"):
        OTConfig(algorithm="newton")


def test_both_solvers_give_the_same_rewards():
    episodes = [walk(T, seed=40 + T) for T in (5, 33, 200)]
    expert = walk(150, seed=41)
    fast = fast_label(episodes, [expert], threshold=1e-6)
    slow = ot_label(episodes, [expert], algorithm="sinkhorn")
    assert bucket_length(200) == 256
    for r_fast, r_slow in zip(fast.rewards, slow.rewards):
        np.testing.assert_allclose(r_fast, r_slow, rtol=1e-4)


def test_rejects_bad_settings():
    for bad in ({"max_iterations": 0}, {"memory": -1}, {"threshold": 0.0}, {"patience": 0}, {"absorb_at": 0.0},
                {"restart_factor": 1.0}, {"check_every": 0}, {"mixing": 0.0}):  # fmt: skip
        with pytest.raises(ValueError):
            AndersonSinkhorn(**bad)
    assert hash(AndersonSinkhorn()) == hash(AndersonSinkhorn())  # a static jit argument
