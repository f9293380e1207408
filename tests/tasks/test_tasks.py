"""Each task's logic without the Prefect engine (`task.fn(...)`), on tiny data.

The autouse `isolated_home` fixture gives every test its own `$OTPIPE_HOME`, so the
content-addressed artifact folders start empty.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from otpipe.data.schema import read_dataset, read_meta, shard_paths
from otpipe.labelling.label import INFO_KEY, Labeller, label_dataset, merge_reports
from tasks.datasets import prepare_dataset, reshard_dataset
from tasks.experts import select_experts
from tasks.labels import LABELS_FILE, label_shard, merge_labels
from tasks.training import evaluate_policy, read_evaluation, seed_run, train_policy

LENGTHS = (6, 9, 5, 7)
OT = Labeller.of("ot", {"epsilon": 0.05, "max_iterations": 3000})
TRUE = Labeller.of("true")
EXPERTS_INFO = {"top_k": 1, "demo_path": None, "rank_by": "return"}


def mtimes(folder: Path) -> dict:
    return {p: p.stat().st_mtime_ns for p in Path(folder).rglob("*") if p.is_file()}


def label_all(dataset: Path, experts: Path, labeller: Labeller) -> list[Path]:
    return [
        Path(label_shard.fn(dataset=dataset, shard=shard, experts=experts, labeller=labeller))
        for shard in shard_paths(dataset)
    ]


def merge(dataset, shards, experts, labeller) -> Path:
    return Path(
        merge_labels.fn(dataset=dataset, labels=shards, experts=experts, labeller=labeller, experts_info=EXPERTS_INFO)
    )


@pytest.fixture
def sharded(make_dataset):
    """Four episodes in two shards, with rewards, and its best episode as the expert."""
    dataset = make_dataset(lengths=LENGTHS, episodes_per_shard=2)
    experts = Path(select_experts.fn(dataset=dataset, top_k=1, demo=None, rank_by="return"))
    return dataset, experts


# ---------------------------------------------------------------- data


def test_prepare_dataset_writes_a_valid_dataset_once(isolated_home, capsys):
    args = dict(make="hopper-random", transitions=300, seed=0, episodes_per_shard=5)
    out = Path(prepare_dataset.fn(**args))
    assert "make hopper-random: 300/300 transitions" in capsys.readouterr().out  # the progress log's last line
    assert out.parent == isolated_home / "artifacts" / "prepare_dataset"
    ds = read_dataset(out)  # validates against the data contract
    assert (ds.meta.name, ds.meta.env_id, ds.meta.obs_dim, ds.meta.act_dim) == ("hopper-random", "Hopper-v5", 11, 3)
    assert ds.table.num_rows == ds.meta.transitions == 300
    assert len(shard_paths(out)) == -(-ds.meta.episodes // 5)

    before = mtimes(out)
    assert Path(prepare_dataset.fn(**args)) == out  # a folder a dead run completed is kept
    assert mtimes(out) == before
    assert Path(prepare_dataset.fn(**{**args, "seed": 1})) != out


def test_reshard_dataset_copies_the_rows_into_new_shards(make_dataset):
    source = make_dataset(lengths=LENGTHS)
    out = Path(reshard_dataset.fn(dataset=source, episodes_per_shard=1))
    assert len(shard_paths(source)) == 1 and len(shard_paths(out)) == len(LENGTHS)
    assert read_dataset(out).table.equals(read_dataset(source).table)
    assert Path(reshard_dataset.fn(dataset=source, episodes_per_shard=2)) != out


def test_select_experts_top_k_and_demo(make_dataset):
    dataset = make_dataset(lengths=LENGTHS)
    returns = read_dataset(dataset).episode_returns()
    best_two = returns.sort("return", descending=True)["episode_id"].head(2).to_list()
    top = read_dataset(select_experts.fn(dataset=dataset, top_k=2, demo=None, rank_by="return"))
    assert sorted(np.unique(top.column("episode_id")).tolist()) == sorted(best_two)
    assert top.meta.extra["expert_episode_ids"] == best_two

    demo = make_dataset(lengths=(4, 4), seed=7, name="demo")
    experts = read_dataset(select_experts.fn(dataset=dataset, top_k=1, demo=demo, rank_by="return"))
    assert experts.table.equals(read_dataset(demo).table)


# ---------------------------------------------------------------- labels


def test_true_labels_are_the_true_rewards(sharded):
    dataset, experts = sharded
    shards = label_all(dataset, experts, TRUE)
    assert len(shards) == 2
    labelled = read_dataset(merge(dataset, shards, experts, TRUE))
    source = read_dataset(dataset)
    np.testing.assert_array_equal(labelled.column("reward"), source.column("reward"))
    np.testing.assert_array_equal(labelled.column("true_reward"), source.column("reward"))
    assert labelled.meta.labeller["method"] == "true"
    assert labelled.meta.extra["label_quality"]["step_correlation"] == pytest.approx(1.0)


def test_ot_labels_per_shard_are_what_otpipe_label_writes(sharded, tmp_path):
    dataset, experts = sharded
    shards = label_all(dataset, experts, OT)
    shard_info = [json.loads(pq.read_schema(s / LABELS_FILE).metadata[INFO_KEY]) for s in shards]
    assert [i["episodes"] for i in shard_info] == [2, 2]
    out = merge(dataset, shards, experts, OT)

    labelled = read_dataset(out)
    rewards = labelled.column("reward")
    assert ((rewards > 0) & (rewards <= 5.0)).all()
    np.testing.assert_array_equal(labelled.column("true_reward"), read_dataset(dataset).column("reward"))
    # The command line's path (the same two steps in one process) writes the same labels.
    cli = label_dataset(
        dataset, tmp_path / "cli", method="ot", experts=1, params={"epsilon": 0.05, "max_iterations": 3000}
    )
    np.testing.assert_array_equal(rewards, cli.column("reward"))
    assert cli.meta.labeller["params"] == read_meta(out).labeller["params"]

    report = json.loads((out / "dataset.json").read_text())["labeller"]["report"]
    assert report["episodes"] == len(LENGTHS)
    assert report["chosen_expert_counts"] == [len(LENGTHS)]  # one expert, chosen by every episode
    assert report["max_iterations_used"] == max(i["max_iterations_used"] for i in shard_info)
    assert read_meta(out).labeller["params"]["epsilon"] == 0.05


def test_merge_labels_refuses_shards_that_do_not_line_up(sharded):
    dataset, experts = sharded
    shards = label_all(dataset, experts, TRUE)
    with pytest.raises(ValueError, match="do not line up"):
        merge(dataset, shards[::-1], experts, TRUE)
    with pytest.raises(ValueError, match="do not line up"):
        merge(dataset, shards[:1], experts, TRUE)


# ---------------------------------------------------------------- training


def test_train_and_evaluate_write_their_files():
    from otpipe.config import learner_config

    dataset = Path(prepare_dataset.fn(make="hopper-random", transitions=400, seed=0, episodes_per_shard=10))
    config = learner_config("iql", {"hidden": [32, 32], "batch_size": 32}, steps=20)
    args = dict(dataset=dataset, experts=None, learner="iql", config=config, steps=20, seeds=[0, 1])
    trained = Path(train_policy.fn(**args))
    for seed in (0, 1):
        summary = json.loads((seed_run(trained, seed) / "run.json").read_text())
        assert (summary["algo"], summary["steps"], summary["seed"]) == ("iql", 20, seed)
        assert summary["config"]["hidden"] == [32, 32]
        assert (seed_run(trained, seed) / "policy.safetensors").is_file()
    before = mtimes(trained)
    assert Path(train_policy.fn(**args)) == trained
    assert mtimes(trained) == before  # finished: not retrained

    evaluated = Path(evaluate_policy.fn(run=seed_run(trained, 0), episodes=1, seed=0))
    evaluation = read_evaluation(evaluated)
    assert evaluation["env_id"] == "Hopper-v5" and evaluation["episodes"] == 1
    assert np.isfinite(evaluation["normalized_score"])


def test_merge_reports_adds_counts_concatenates_lists_and_takes_maxima():
    first = {
        "episodes": 2,
        "max_marginal_error": 0.5,
        "not_converged_episodes": [1],
        "chosen_expert_counts": [1, 2],
        "solver": "sinkhorn",
    }
    second = {
        "episodes": 3,
        "max_marginal_error": 0.1,
        "not_converged_episodes": [7],
        "chosen_expert_counts": [0, 0, 3],
        "solver": "other",
        "extra": 1,
    }
    merged = merge_reports([first, second])
    assert merged == {
        "episodes": 5,
        "max_marginal_error": 0.5,
        "not_converged_episodes": [1, 7],
        "chosen_expert_counts": [1, 2, 3],
        "solver": "sinkhorn",  # neither a number nor a list: the first shard's
        "extra": 1,
    }
    assert first["not_converged_episodes"] == [1] and first["chosen_expert_counts"] == [1, 2]  # inputs untouched
    assert merge_reports([]) == {}
    assert merge_reports([first]) == first


@pytest.mark.parametrize(
    "groups, expected",
    [
        ([[3], [5]], [(10, 40), (20, 40), (30, 40), (40, 40)]),
        ([[3, 5], [7]], [(20, 60), (40, 60), (50, 60), (60, 60)]),  # DemoDICE's, a seed per core
    ],
    ids=["one-at-a-time", "stacks-of-two-then-one"],
)
def test_progress_of_seeds_trained_in_turn_counts_the_updates_of_all(monkeypatch, groups, expected):
    """Stacks one after another, each from its own step 1: the line counts every seed's
    updates (a rate and an ETA over the whole training, not the last stack's steps over
    the first's time)."""
    from otpipe.agents import train
    from otpipe.config import learner_config
    from tasks import training as training_tasks
    from tasks.progress import ProgressLog

    monkeypatch.setattr(training_tasks, "LOG_EVERY", 10)
    monkeypatch.setattr(train, "seed_groups", lambda learner, seeds: groups)
    dataset = Path(prepare_dataset.fn(make="hopper-random", transitions=400, seed=0, episodes_per_shard=10))
    seen = []  # the training's progress only, not the data step's
    monkeypatch.setattr(ProgressLog, "update", lambda self, done, note="": seen.append((done, self.total)))
    config = learner_config("iql", {"hidden": [32, 32], "batch_size": 32}, steps=20)
    seeds = [seed for group in groups for seed in group]
    train_policy.fn(dataset=dataset, experts=None, learner="iql", config=config, steps=20, seeds=seeds)
    assert seen == expected
