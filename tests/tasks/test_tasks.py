"""Each task's logic without the Prefect engine (`task.fn(...)`), on tiny data.

The autouse `isolated_home` fixture gives every test its own `$OTPIPE_HOME`, so the
content-addressed artifact folders start empty.
"""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pyarrow.parquet as pq
import pytest

from otpipe.data.schema import read_dataset, read_meta, shard_paths
from otpipe.labelling.registry import get_labeller
from tasks import caching
from tasks.caching import artifact_dir, content_cache_key, input_digest
from tasks.data import prepare_dataset, reshard_dataset, select_experts_task
from tasks.label import label_shard, merge_labels, merge_reports
from tasks.train import evaluate_policy, train_policy

LENGTHS = (6, 9, 5, 7)
OT_PARAMS = {"epsilon": 0.05, "max_iterations": 3000}


def mtimes(folder: Path) -> dict:
    return {p: p.stat().st_mtime_ns for p in Path(folder).rglob("*") if p.is_file()}


def label_all(dataset: Path, experts: Path, method: str, params: dict) -> list[Path]:
    return [Path(label_shard.fn(dataset=dataset, shard=shard, experts=experts, method=method, params=params)) for shard in shard_paths(dataset)]


@pytest.fixture
def sharded(make_dataset):
    """Four episodes in two shards, with rewards, and its best episode as the expert."""
    dataset = make_dataset(lengths=LENGTHS, episodes_per_shard=2)
    experts = Path(select_experts_task.fn(dataset=dataset, top_k=1, demo=None, rank_by="return"))
    return dataset, experts


# ---------------------------------------------------------------- data


def test_prepare_dataset_writes_a_valid_dataset_once(isolated_home):
    args = dict(make="hopper-random", transitions=300, seed=0, episodes_per_shard=5)
    out = Path(prepare_dataset.fn(**args))
    assert out.parent == isolated_home / "artifacts" / "prepare_dataset"
    ds = read_dataset(out)  # validates against the data contract
    assert (ds.meta.name, ds.meta.env_id, ds.meta.obs_dim, ds.meta.act_dim) == ("hopper-random", "Hopper-v5", 11, 3)
    assert ds.table.num_rows == ds.meta.transitions == 300
    assert len(shard_paths(out)) == -(-ds.meta.episodes // 5)

    before = mtimes(out)
    assert Path(prepare_dataset.fn(**args)) == out
    assert mtimes(out) == before  # returned, not rewritten
    assert Path(prepare_dataset.fn(**{**args, "seed": 1})) != out


def test_reshard_dataset_copies_the_rows_into_new_shards(make_dataset):
    source = make_dataset(lengths=LENGTHS)
    out = Path(reshard_dataset.fn(dataset=source, episodes_per_shard=1))
    assert len(shard_paths(source)) == 1 and len(shard_paths(out)) == len(LENGTHS)
    assert read_dataset(out).table.equals(read_dataset(source).table)
    assert Path(reshard_dataset.fn(dataset=source, episodes_per_shard=1)) == out
    assert Path(reshard_dataset.fn(dataset=source, episodes_per_shard=2)) != out


def test_select_experts_top_k_and_demo(make_dataset):
    dataset = make_dataset(lengths=LENGTHS)
    returns = read_dataset(dataset).episode_returns()
    best_two = returns.sort("return", descending=True)["episode_id"].head(2).to_list()
    top = read_dataset(select_experts_task.fn(dataset=dataset, top_k=2, demo=None, rank_by="return"))
    assert sorted(np.unique(top.column("episode_id")).tolist()) == sorted(best_two)
    assert top.meta.extra["expert_episode_ids"] == best_two

    demo = make_dataset(lengths=(4, 4), seed=7, name="demo")
    experts = read_dataset(select_experts_task.fn(dataset=dataset, top_k=None, demo=demo, rank_by="return"))
    assert experts.table.equals(read_dataset(demo).table)


# ---------------------------------------------------------------- labels


def test_true_labels_are_the_true_rewards(sharded):
    dataset, experts = sharded
    shards = label_all(dataset, experts, "true", {})
    assert len(shards) == 2
    labelled = read_dataset(merge_labels.fn(dataset=dataset, labels=shards, experts=experts, method="true", params={}))
    source = read_dataset(dataset)
    np.testing.assert_array_equal(labelled.column("reward"), source.column("reward"))
    np.testing.assert_array_equal(labelled.column("true_reward"), source.column("reward"))
    assert labelled.meta.labeller["method"] == "true"
    assert labelled.meta.extra["label_quality"]["step_correlation"] == pytest.approx(1.0)


def test_ot_labels_per_shard_match_labelling_the_whole_dataset(sharded):
    dataset, experts = sharded
    shards = label_all(dataset, experts, "ot", OT_PARAMS)
    shard_info = [json.loads(pq.read_schema(s).metadata[b"otpipe.labels.info"]) for s in shards]
    assert [i["episodes"] for i in shard_info] == [2, 2]
    out = Path(merge_labels.fn(dataset=dataset, labels=shards, experts=experts, method="ot", params=OT_PARAMS))

    labelled = read_dataset(out)
    rewards = labelled.column("reward")
    assert ((rewards > 0) & (rewards <= 5.0)).all()
    np.testing.assert_array_equal(labelled.column("true_reward"), read_dataset(dataset).column("reward"))
    whole = get_labeller("ot")(read_dataset(dataset), read_dataset(experts), OT_PARAMS)
    np.testing.assert_allclose(rewards, whole.rewards, rtol=1e-5, atol=1e-6)

    report = json.loads((out / "dataset.json").read_text())["labeller"]["report"]
    assert report["episodes"] == len(LENGTHS)
    assert report["chosen_expert_counts"] == [len(LENGTHS)]  # one expert, chosen by every episode
    assert report["max_iterations_used"] == max(i["max_iterations_used"] for i in shard_info)
    assert read_meta(out).labeller["params"] == OT_PARAMS


def test_merge_labels_refuses_shards_that_do_not_line_up(sharded):
    dataset, experts = sharded
    shards = label_all(dataset, experts, "true", {})
    with pytest.raises(ValueError, match="do not line up"):
        merge_labels.fn(dataset=dataset, labels=shards[::-1], experts=experts, method="true", params={})
    with pytest.raises(ValueError, match="do not line up"):
        merge_labels.fn(dataset=dataset, labels=shards[:1], experts=experts, method="true", params={})


# ---------------------------------------------------------------- training


def test_train_and_evaluate_write_their_files():
    dataset = Path(prepare_dataset.fn(make="hopper-random", transitions=400, seed=0, episodes_per_shard=10))
    args = dict(dataset=dataset, algo="iql", params={"hidden": [32, 32], "batch_size": 32}, steps=20, seed=0)
    run = Path(train_policy.fn(**args))
    summary = json.loads((run / "run.json").read_text())
    assert (summary["algo"], summary["steps"], summary["seed"]) == ("iql", 20, 0)
    assert summary["config"]["hidden"] == [32, 32]
    assert (run / "policy.safetensors").is_file()
    before = mtimes(run)
    assert Path(train_policy.fn(**args)) == run
    assert mtimes(run) == before  # finished: not retrained

    evaluation_file = Path(evaluate_policy.fn(run=run, episodes=1, seed=0))
    assert evaluation_file.name == "evaluation.json"
    evaluation = json.loads(evaluation_file.read_text())
    assert evaluation["env_id"] == "Hopper-v5" and evaluation["episodes"] == 1
    assert np.isfinite(evaluation["normalized_score"])


# ---------------------------------------------------------------- caching


def a_task(dataset, k):
    return dataset, k


def a_task_edited(dataset, k):
    return k, dataset


a_task_edited.__qualname__ = a_task_edited.__name__ = "a_task"  # the same task, its code edited


def test_input_digest_follows_file_contents_not_paths(tmp_path):
    folder = tmp_path / "data"
    (folder / "sub").mkdir(parents=True)
    (folder / "sub" / "part.parquet").write_bytes(b"one")
    args = {"dataset": folder, "k": 1}
    first = input_digest(a_task, args)
    assert input_digest(a_task, {"k": 1, "dataset": folder}) == first
    assert input_digest(a_task, {"dataset": Path(str(folder)), "k": 1}) == first

    (folder / ".lock").write_text("ignored")  # hidden files are not content
    assert input_digest(a_task, args) == first
    (folder / "sub" / "part.parquet").write_bytes(b"changed")
    changed = input_digest(a_task, args)
    assert changed != first
    (folder / "sub" / "part.parquet").write_bytes(b"one")
    assert input_digest(a_task, args) == first  # content, not modification time
    (folder / "sub" / "part.parquet").rename(folder / "sub" / "other.parquet")
    assert input_digest(a_task, args) != first  # file names count too
    (folder / "sub" / "other.parquet").rename(folder / "sub" / "part.parquet")

    assert input_digest(a_task, {"dataset": folder, "k": 2}) != first
    assert input_digest(a_task, {"dataset": folder, "k": {"b": 1, "a": 2}}) == input_digest(a_task, {"dataset": folder, "k": {"a": 2, "b": 1}})
    assert input_digest(a_task_edited, args) != first  # the task's code counts


def test_input_digest_hashes_paths_inside_lists(tmp_path):
    files = [tmp_path / "a.parquet", tmp_path / "b.parquet"]
    for f in files:
        f.write_bytes(f.name.encode())
    first = input_digest(a_task, {"dataset": files, "k": 0})
    files[1].write_bytes(b"something else")
    assert input_digest(a_task, {"dataset": files, "k": 0}) != first


def test_artifact_dir_and_cache_key_use_the_digest(isolated_home, tmp_path):
    args = {"dataset": tmp_path, "k": 1}
    digest = input_digest(a_task, args)
    assert artifact_dir(a_task, args) == isolated_home / "artifacts" / "a_task" / digest
    context = SimpleNamespace(task=SimpleNamespace(fn=a_task))
    assert content_cache_key(context, args) == f"a_task-{digest}"
    # A Prefect task and its function have the same digest.
    assert input_digest(train_policy, {"k": 1}) == input_digest(train_policy.fn, {"k": 1})


def test_missing_paths_hash_as_missing(tmp_path):
    assert caching.path_digest(tmp_path / "nothing") == "missing"


def test_merge_reports_adds_counts_concatenates_lists_and_takes_maxima():
    first = {"episodes": 2, "max_marginal_error": 0.5, "not_converged_episodes": [1], "chosen_expert_counts": [1, 2], "solver": "sinkhorn"}
    second = {"episodes": 3, "max_marginal_error": 0.1, "not_converged_episodes": [7], "chosen_expert_counts": [0, 0, 3], "solver": "other", "extra": 1}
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


def test_source_digest_is_the_imported_code_even_after_the_file_changes(tmp_path, monkeypatch):
    """A long run whose task files are edited meanwhile keeps its cache keys (and does not crash)."""
    import importlib

    (tmp_path / "edited_tasks.py").write_text("def step(x):\n    return x + 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    module = importlib.import_module("edited_tasks")
    caching.remember_sources(module.step)
    before = input_digest(module.step, {"x": 1})
    (tmp_path / "edited_tasks.py").write_text("# a line more\n\ndef step(x):\n    return x + 2\n")
    assert input_digest(module.step, {"x": 1}) == before
    # The shipped tasks took theirs at import.
    assert all(hasattr(t.fn, "__otpipe_source_digest__") for t in (label_shard, merge_labels, train_policy, evaluate_policy, prepare_dataset))
