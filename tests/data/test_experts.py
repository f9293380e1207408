import numpy as np
import pytest

from otpipe.data.experts import ExpertSpec, episode_scores, select_experts, top_k_episode_ids
from otpipe.data.schema import DatasetError, read_dataset


def test_top_k_by_return(make_dataset):
    ds = read_dataset(make_dataset(lengths=(5, 8, 3, 6), seed=3))
    returns = ds.episode_returns()["return"].to_numpy()
    assert top_k_episode_ids(ds, 2) == list(np.argsort(-returns)[:2])
    experts = select_experts(ds, ExpertSpec.parse("2"))
    assert experts.meta.episodes == 2
    assert sorted(set(experts.column("episode_id"))) == sorted(np.argsort(-returns)[:2])


def test_antmaze_rank_divides_by_start_distance(make_dataset):
    ds = read_dataset(make_dataset(lengths=(4, 4, 4), seed=5))
    scores = episode_scores(ds, "antmaze")["score"].to_numpy()
    _, starts, _ = ds.episode_bounds()
    dist = np.linalg.norm(ds.column("observation")[starts, :2], axis=1)
    np.testing.assert_allclose(scores, ds.episode_returns()["return"].to_numpy() / (1e-4 + dist), rtol=1e-5)


def test_demo_dataset_spec_and_dimension_check(make_dataset):
    ds = read_dataset(make_dataset(lengths=(4, 4)))
    demos = make_dataset(lengths=(3,), seed=9, name="demo")
    assert select_experts(ds, ExpertSpec.parse(str(demos))).meta.episodes == 1
    wrong = make_dataset(lengths=(3,), obs_dim=5, name="wrong")
    with pytest.raises(DatasetError, match="demo dims"):
        select_experts(ds, ExpertSpec.parse(str(wrong)))


def test_bad_k(make_dataset):
    ds = read_dataset(make_dataset(lengths=(4, 4)))
    with pytest.raises(ValueError, match="has 2"):
        top_k_episode_ids(ds, 3)
    with pytest.raises(ValueError):
        top_k_episode_ids(ds, 0)


def test_unlabelled_dataset_cannot_rank(make_dataset):
    ds = read_dataset(make_dataset(rewards=False))
    with pytest.raises(DatasetError, match="nulls"):
        top_k_episode_ids(ds, 1)
