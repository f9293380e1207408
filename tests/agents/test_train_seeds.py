"""`train_seeds`: a run folder per seed, stacked or one at a time, resumable, with
evaluations and progress per seed; `train` is the same path for one seed."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from safetensors.numpy import load_file

from otpipe.agents.loop import TrainingDiverged
from otpipe.agents.train import load_policy, seed_dir, train, train_seeds
from tests.helpers import ACT_DIM, OBS_DIM, TINY, losses

RUN_FILES = ["checkpoints", "history.jsonl", "policy.safetensors", "run.json"]


@pytest.fixture
def dataset(make_dataset):
    # The loop tests' shapes, so that their compiled programs are reused.
    return make_dataset(lengths=(20, 30, 14), obs_dim=OBS_DIM, act_dim=ACT_DIM, env_id="Hopper-v5")


def history(run) -> list[dict]:
    return [json.loads(line) for line in (run / "history.jsonl").read_text().splitlines()]


def test_each_seed_gets_its_run_folder_with_evaluations_and_progress(tmp_path, dataset):
    logged = []
    common = dict(algo="iql", steps=20, config=TINY, log_every=10, eval_every=20, eval_episodes=1)
    summaries = train_seeds(dataset, tmp_path / "stacked", seeds=[0, 1], on_log=logged.append, stacked=True, **common)

    assert sorted(summaries) == [0, 1]
    for seed, summary in summaries.items():
        run = seed_dir(tmp_path / "stacked", seed)
        assert sorted(p.name for p in run.iterdir()) == RUN_FILES
        assert json.loads((run / "run.json").read_text()) == summary
        assert summary["seed"] == seed and summary["stacked_with"] == [0, 1] and summary["updates_this_run"] == 20
        assert [r["step"] for r in history(run)] == [10, 20] and "eval/normalized_score" in history(run)[-1]
        assert load_policy(run).metadata["seed"] == seed
    assert [r["step"] for r in logged] == [10, 20] and all(r["time/updates_per_s"] > 0 for r in logged)
    assert logged[0]["last_scores"] == {0: None, 1: None}
    assert logged[1]["last_scores"] == {s: summaries[s]["evaluation"]["eval/normalized_score"] for s in (0, 1)}
    assert logged[1]["seeds"][1] == history(seed_dir(tmp_path / "stacked", 1))[-1]

    # One at a time: the same folders; seed 1's is exactly what `train` writes for seed 1
    # (one code path), and its parameters equal the stacked seed 1's to float tolerance.
    apart = train_seeds(dataset, tmp_path / "apart", seeds=[0, 1], stacked=False, **common)
    assert apart[1]["stacked_with"] == [1]
    assert sorted(p.name for p in seed_dir(tmp_path / "apart", 1).iterdir()) == RUN_FILES
    single = train(dataset, tmp_path / "single", seed=1, **common)
    assert losses(history(tmp_path / "single")) == losses(history(seed_dir(tmp_path / "apart", 1)))
    assert single["evaluation"] == apart[1]["evaluation"]
    alone = load_file(str(tmp_path / "single" / "policy.safetensors"))
    apart_1 = load_file(str(seed_dir(tmp_path / "apart", 1) / "policy.safetensors"))
    for name, together in load_file(str(seed_dir(tmp_path / "stacked", 1) / "policy.safetensors")).items():
        np.testing.assert_array_equal(apart_1[name], alone[name])
        np.testing.assert_allclose(together, alone[name], rtol=1e-4, atol=1e-6)


class Interrupted(Exception):
    pass


def test_an_interrupted_call_continues_where_it_stopped(tmp_path, dataset):
    common = dict(algo="iql", steps=40, seeds=[2, 3], config=TINY, log_every=10, checkpoint_every=20, stacked=True)
    full = train_seeds(dataset, tmp_path / "full", **common)

    def crash_at_30(record):
        if record["step"] == 30:
            raise Interrupted

    with pytest.raises(Interrupted):
        train_seeds(dataset, tmp_path / "run", on_log=crash_at_30, **common)
    assert not (seed_dir(tmp_path / "run", 2) / "policy.safetensors").exists()
    resumed = train_seeds(dataset, tmp_path / "run", **common)
    for seed in (2, 3):
        assert resumed[seed]["resumed_at"] == 20 and full[seed]["resumed_at"] == 0
        assert losses(history(seed_dir(tmp_path / "run", seed))) == losses(history(seed_dir(tmp_path / "full", seed)))
        assert load_file(str(seed_dir(tmp_path / "run", seed) / "policy.safetensors")).keys()


def test_seeds_trained_apart_and_stopped_continue_apart_when_asked_to_stack(tmp_path, dataset):
    """Seed 2 finished and seed 3 stopped mid-way, one at a time: a stacked call has no step
    both can start a stack from, so each continues from its own checkpoints."""
    common = dict(algo="iql", steps=40, config=TINY, log_every=10, checkpoint_every=20)
    train_seeds(dataset, tmp_path / "full", seeds=[2, 3], stacked=False, **common)

    def crash_seed_3_at_30(record):
        if 3 in record["seeds"] and record["step"] == 30:
            raise Interrupted

    with pytest.raises(Interrupted):
        train_seeds(dataset, tmp_path / "run", seeds=[2, 3], on_log=crash_seed_3_at_30, stacked=False, **common)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # "starting over" would be a warning
        resumed = train_seeds(dataset, tmp_path / "run", seeds=[2, 3], stacked=True, **common)
    assert resumed[2]["resumed_at"] == 40 and resumed[3]["resumed_at"] == 20
    assert resumed[2]["stacked_with"] == [2] and resumed[3]["stacked_with"] == [3]
    for seed in (2, 3):
        assert losses(history(seed_dir(tmp_path / "run", seed))) == losses(history(seed_dir(tmp_path / "full", seed)))


def test_a_diverging_training_saves_no_policy(tmp_path, dataset):
    with pytest.raises(TrainingDiverged, match="iql seed 0 diverged: non-finite"):
        train(dataset, tmp_path / "run", steps=40, config={**TINY, "critic_lr": 1e12, "value_lr": 1e12}, log_every=10)
    assert not (tmp_path / "run" / "policy.safetensors").exists() and not (tmp_path / "run" / "run.json").exists()


def test_seeds_must_be_distinct(tmp_path, dataset):
    with pytest.raises(ValueError, match=r"seeds \[1, 1\] must be one or more distinct seeds"):
        train_seeds(dataset, tmp_path / "run", algo="iql", steps=10, seeds=[1, 1])


def test_steps_must_be_positive(tmp_path, dataset):
    with pytest.raises(ValueError, match=r"steps \(0\) and log_every \(10\) must be > 0"):
        train(dataset, tmp_path / "run", steps=0, config=TINY, log_every=10)
