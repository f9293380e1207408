"""OT reward labelling against a float64 NumPy/SciPy reference of the whole recipe."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from otpipe.data.schema import Dataset, DatasetMeta, make_table
from otpipe.labelling.ot import (
    OTConfig,
    OTConvergenceWarning,
    atoms,
    bucket_length,
    label_dataset_ot,
    ot_label,
    ot_label_dataset,
    ot_rewards,
)
from otpipe.labelling.sinkhorn import Sinkhorn
from tests.helpers import D, assert_close, gaussian, reference_rewards, walk


def quiet_label(*args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # ot_label reports, it never warns
        return ot_label(*args, **kw)


# ------------------------------------------------------------------------ accuracy


EXPERT = walk(60, seed=100)


def test_rewards_match_float64_reference_at_every_length():
    episodes = [walk(T, seed=T) for T in (1, 2, 17, 100)]
    result = quiet_label(episodes, [EXPERT])
    assert result.all_converged and (result.marginal_error <= 1e-6).all()
    for episode, rewards in zip(episodes, result.rewards):
        assert_close(rewards, reference_rewards(episode, [EXPERT])[0], what=f"T={len(episode)}")


def test_long_episode_matches_reference():
    episode, expert = walk(1000, seed=1), walk(100, seed=2)
    (rewards,) = ot_rewards([episode], [expert])
    assert_close(rewards, reference_rewards(episode, [expert])[0], what="T=1000")


def test_several_experts_keep_the_largest_reward_sum():
    experts = [walk(60, seed=200 + k, offset=offset) for k, offset in enumerate(np.eye(3, D) * 3)]
    rng = np.random.default_rng(0)
    episodes = [experts[2][:17] + rng.normal(0, 0.05, (17, D)), experts[1][10:40], walk(100, seed=7)]
    episodes = [e.astype(np.float32) for e in episodes]
    result = quiet_label(episodes, experts)
    for i, episode in enumerate(episodes):
        reference, chosen, sums = reference_rewards(episode, experts)
        assert result.chosen_expert[i] == chosen == np.argmax(result.reward_sums[i])
        np.testing.assert_allclose(result.reward_sums[i], sums, rtol=1e-3)
        assert_close(result.rewards[i], reference, what=f"episode {i}")
    assert list(result.chosen_expert[:2]) == [2, 1]
    assert result.converged.shape == result.iterations.shape == (3, 3)


def _degenerate_cases():
    base = walk(17, seed=3)
    zeros = base.copy()
    zeros[[0, 5, 6]] = 0.0
    expert_zeros = EXPERT.copy()
    expert_zeros[:4] = 0.0
    constant = np.tile(base[:1], (17, 1))
    opposite = (walk(17, seed=4, offset=np.full(D, 100.0)), walk(60, seed=5, offset=np.full(D, -100.0)))
    return {
        "far-apart": [opposite[0]], "far-apart-expert": [opposite[1]],
        "identical": [EXPERT], "identical-expert": [EXPERT],
        "zero-vectors": [zeros, np.zeros((17, D), np.float32)], "zero-vectors-expert": [expert_zeros],
        "constant": [constant], "constant-expert": [np.tile(EXPERT[:1], (60, 1))],
    }  # fmt: skip


@pytest.mark.parametrize("case", ["far-apart", "identical", "zero-vectors", "constant"])
def test_degenerate_clouds_match_reference(case):
    cases = _degenerate_cases()
    episodes, experts = cases[case], cases[f"{case}-expert"]
    result = quiet_label(episodes, experts)
    assert result.all_converged
    for episode, rewards in zip(episodes, result.rewards):
        assert np.isfinite(rewards).all()
        assert_close(rewards, reference_rewards(episode, experts)[0], what=case)
    if case == "zero-vectors":  # an all-zero episode is at cosine distance 1 from everything
        np.testing.assert_allclose(result.rewards[1], 5 * np.exp(-5 / D), rtol=1e-5)
    if case == "constant":  # every step has the same matches
        np.testing.assert_allclose(result.rewards[0], result.rewards[0][0], rtol=1e-5)


@pytest.mark.parametrize("lengths", [(3, 500), (500, 3)])
def test_very_unequal_lengths(lengths):
    episode, expert = walk(lengths[0], seed=8), walk(lengths[1], seed=9)
    result = quiet_label([episode], [expert])
    assert result.all_converged
    assert_close(result.rewards[0], reference_rewards(episode, [expert])[0], what=f"{lengths}")


def test_expert_labelled_against_itself_scores_highest():
    rng = np.random.default_rng(1)
    noisy = (EXPERT + rng.normal(0, 0.1, EXPERT.shape)).astype(np.float32)
    others = [walk(60, seed=s) for s in range(20, 24)] + [noisy, EXPERT[:30]]
    result = quiet_label([EXPERT, *others], [EXPERT])
    means = np.array([r.mean() for r in result.rewards])
    assert means[0] > means[1:].max()
    assert np.median(result.rewards[0]) > max(np.median(r) for r in result.rewards[1:])
    # OT compares clouds, not sequences: the expert reversed (and, for the cosine, rescaled)
    # is the same cloud and gets the same rewards, in reverse order.
    (backwards,) = quiet_label([EXPERT[::-1] * 1.5], [EXPERT]).rewards
    np.testing.assert_allclose(backwards[::-1], result.rewards[0], rtol=1e-4)


# ----------------------------------------------------------- solver budget / reports


def test_non_convergence_is_reported_per_episode_and_warned():
    episodes = [walk(1, seed=1), gaussian(17, seed=2), gaussian(30, seed=3)]
    experts = [gaussian(60, seed=4)]
    result = quiet_label(episodes, experts, max_iterations=5)
    assert result.converged[:, 0].tolist() == [True, False, False]  # a single atom is exact at once
    assert result.iterations[:, 0].tolist() == [1, 5, 5]  # converged at the first test, or the cap
    assert (result.marginal_error[1:] > 1e-6).all()
    assert result.not_converged.tolist() == [1, 2] and not result.all_converged
    with pytest.warns(OTConvergenceWarning, match=r"2 of 3 episodes .*episodes \[1, 2\]"):
        rewards = ot_rewards(episodes, experts, max_iterations=5)
    assert [r.shape for r in rewards] == [(1,), (17,), (30,)]


def test_reference_mode_is_the_fixed_100_iterations():
    episodes, experts = [gaussian(17, seed=5), walk(100, seed=6)], [gaussian(60, seed=7)]
    config = OTConfig.reference()
    assert (config.threshold, config.max_iterations) == (None, 100)
    result = ot_label(episodes, experts, threshold=config.threshold, max_iterations=config.max_iterations)
    assert (result.iterations == 100).all()
    swapped = ot_label(episodes, experts, solver=Sinkhorn(threshold=None, max_iterations=100))  # the solver slot
    np.testing.assert_array_equal(swapped.rewards[0], result.rewards[0])
    with pytest.warns(OTConvergenceWarning, match="after fixed 100"):
        ot_rewards(episodes, experts, threshold=None, max_iterations=100)
    for episode, rewards in zip(episodes, result.rewards):
        assert_close(rewards, reference_rewards(episode, experts, iterations=100)[0], what="100 iterations")
    # ... and it is not the converged answer: the short, unstructured episode is far from it.
    converged = quiet_label(episodes, experts)
    assert converged.converged[0, 0] and not result.converged[0, 0]
    assert np.max(np.abs(result.rewards[0] / converged.rewards[0] - 1)) > 1e-2


# ----------------------------------------------------- costs, atoms and squashing


@pytest.mark.parametrize("cost", ["euclidean", "sqeuclidean"])
def test_other_costs_match_reference(cost):
    episode = walk(17, seed=10)
    result = quiet_label([episode], [EXPERT], cost=cost)
    assert result.all_converged
    assert_close(result.rewards[0], reference_rewards(episode, [EXPERT], cost=cost)[0], what=cost)


def test_linear_squashing_matches_reference():
    episode = walk(17, seed=11)
    result = quiet_label([episode], [EXPERT], squashing="linear", alpha=10.0)
    reference = reference_rewards(episode, [EXPERT], squashing="linear", alpha=10.0)[0]
    assert (result.rewards[0] < 0).all()
    assert_close(result.rewards[0], reference, what="linear")
    np.testing.assert_allclose(result.rewards[0], -10.0 * result.step_costs[0], rtol=1e-6)


def test_atom_kinds():
    obs, act, nxt = walk(6, 3, seed=12), walk(6, 2, seed=13), walk(6, 3, seed=14)
    np.testing.assert_array_equal(atoms(obs), obs)
    np.testing.assert_array_equal(atoms(obs, act, kind="obs+action"), np.concatenate([obs, act], 1))
    np.testing.assert_array_equal(atoms(obs, next_observations=nxt, kind="obs+next_obs"), np.concatenate([obs, nxt], 1))
    assert atoms(obs.astype(np.float64)).dtype == np.float32
    with pytest.raises(ValueError, match="needs actions"):
        atoms(obs, kind="obs+action")
    with pytest.raises(ValueError, match="unknown atom kind"):
        atoms(obs, act, kind="action")
    with pytest.raises(ValueError, match="must be"):
        atoms(obs, act[:4], kind="obs+action")


def walk_dataset(lengths, obs_dim=D, act_dim=2):
    """An in-memory contract dataset whose episodes are random walks (fast for Sinkhorn)."""
    cols = {k: [] for k in ("episode_id", "step", "observation", "action", "terminal", "timeout", "next_observation")}
    for i, T in enumerate(lengths):
        states = walk(T + 1, obs_dim, seed=40 + i)
        cols["episode_id"].append(np.full(T, i))
        cols["step"].append(np.arange(T))
        cols["observation"].append(states[:-1])
        cols["next_observation"].append(states[1:])
        cols["action"].append(walk(T, act_dim, seed=60 + i))
        cols["terminal"].append(np.arange(T) == T - 1)
        cols["timeout"].append(np.zeros(T, bool))
    table = make_table(reward=None, **{k: np.concatenate(v) for k, v in cols.items()})
    meta = DatasetMeta("walks", "Hopper-v5", obs_dim, act_dim, len(lengths), table.num_rows, 0.0, 100.0)
    return Dataset(meta, table)


@pytest.mark.parametrize("kind", ["obs", "obs+action", "obs+next_obs"])
def test_label_dataset_ot_gives_rows_in_table_order(kind):
    dataset = walk_dataset((5, 8, 3, 8))
    ids, starts, lengths = dataset.episode_bounds()
    obs, act, nxt = (dataset.column(c) for c in ("observation", "action", "next_observation"))
    per_row = atoms(obs, act, nxt, kind)
    episodes = [per_row[s : s + n] for s, n in zip(starts, lengths)]
    config = OTConfig(atoms=kind)

    rewards = label_dataset_ot(dataset, dataset.select_episodes([ids[1]]), config)
    assert rewards.shape == (dataset.table.num_rows,) and rewards.dtype == np.float32
    for episode, s, n in zip(episodes, starts, lengths):
        assert_close(rewards[s : s + n], reference_rewards(episode, [episodes[1]])[0], what=kind)
    # Experts as ready-made atoms, or the whole dataset (each of its episodes an expert).
    np.testing.assert_array_equal(label_dataset_ot(dataset, [episodes[1]], config), rewards)
    if kind == "obs":
        result = ot_label_dataset(dataset, dataset, config)
        assert result.reward_sums.shape == (4, 4) and result.chosen_expert.tolist() == [0, 1, 2, 3]


# --------------------------------------------------------------- plumbing, inputs


def test_padding_and_batching_do_not_change_rewards():
    episodes = [walk(T, seed=30 + k) for k, T in enumerate((17, 17, 17, 20))]
    default = quiet_label(episodes, [EXPERT])
    exact_shapes = quiet_label(episodes, [EXPERT], pad_multiple=1, batch_size=2)  # a (2, 17, 5) batch
    assert bucket_length(17, 1) == 17 and bucket_length(17) == 32
    for r1, r2 in zip(default.rewards, exact_shapes.rewards):
        np.testing.assert_allclose(r1, r2, rtol=1e-4)


def test_bucket_lengths():
    lengths = (1, 2, 3, 17, 64, 65, 1000, 1024, 1025)
    assert [bucket_length(n) for n in lengths] == [1, 2, 4, 32, 64, 128, 1024, 1024, 1088]


def test_result_is_immutable_and_config_validated():
    result = quiet_label([walk(2, seed=1)], [EXPERT])
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.rewards = ()
    with pytest.raises(ValueError):
        result.rewards[0][0] = 1.0
    assert result.flat_rewards().shape == (2,)
    for bad in ({"epsilon": 0.0}, {"cost": "l3"}, {"atoms": "pixels"}, {"squashing": "tanh"}, {"threshold": -1.0}):
        with pytest.raises(ValueError):
            OTConfig(**bad)


def test_rejects_bad_inputs():
    with pytest.raises(ValueError, match="atom dimension"):
        ot_label([walk(5, 3)], [walk(5, 4)])
    with pytest.raises(ValueError, match="empty"):
        ot_label([], [EXPERT])
    with pytest.raises(ValueError, match="NaN"):
        ot_label([np.full((3, D), np.nan, np.float32)], [EXPERT])
    with pytest.raises(TypeError, match="sequence"):
        ot_label(walk(5), [EXPERT])


def test_the_configs_choices_are_the_ones_the_labellers_implement():
    from otpipe.labelling import configs, costs, ot, sinkhorn

    assert set(configs.COST_NAMES) == set(costs.COSTS)
    assert set(configs.SQUASHING_NAMES) == set(ot.SQUASHINGS)
    assert isinstance(configs.OTConfig(threshold=1e-4).solver(), sinkhorn.AndersonSinkhorn)
    assert isinstance(configs.OTConfig.reference().solver(), sinkhorn.Sinkhorn)
    with pytest.raises(ValueError, match="unknown cost 'cosin'"):
        configs.OTConfig(cost="cosin")
    with pytest.raises(ValueError, match="threshold must be positive"):
        configs.OTConfig(threshold=0.0)


def test_experts_of_several_lengths_share_one_compiled_program_per_episode_length():
    """Experts padded to one bucket: programs grow with the episodes' length buckets only
    (a program per pair of buckets made 10 AntMaze experts overflow a process's mappings)."""
    import otpipe.labelling.ot as ot

    experts = [walk(n, seed=300 + n) for n in (20, 70, 150)]  # buckets 32, 128, 192
    episodes = [walk(n, seed=n) for n in (10, 12, 100)]  # buckets 16, 128
    ot._solve_bucket.clear_cache()
    result = quiet_label(episodes, experts)
    assert ot._solve_bucket._cache_size() == 2
    for i, episode in enumerate(episodes):  # padding the experts changed no reward
        reference, chosen, sums = reference_rewards(episode, experts)
        assert result.chosen_expert[i] == chosen
        np.testing.assert_allclose(result.reward_sums[i], sums, rtol=1e-3)
        assert_close(result.rewards[i], reference, what=f"episode {i}")
