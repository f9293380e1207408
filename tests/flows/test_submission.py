"""Trainings submitted together to the runner train what each trains alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from safetensors.numpy import load_file

from flows.steps import TrainingJob, run_trainings
from otpipe.config import ExpertsConfig, Method, RunnerConfig, learner_config
from tasks.datasets import prepare_dataset
from tasks.training import read_evaluation


def job(name: str, learner: str, dataset: Path, seeds: tuple[int, ...]) -> TrainingJob:
    config = learner_config(learner, {"hidden": [16, 16], "batch_size": 16}, 30)
    method = Method(name, "true", None, learner, config, ExpertsConfig())
    return TrainingJob(name, method, dataset, None, steps=30, seeds=seeds, eval_episodes=1, eval_seed=0)


def outcome(trained) -> list:
    return [
        [(seed, load_file(str(Path(run) / "policy.safetensors")), read_evaluation(ev)) for seed, run, ev in t.runs]
        for t in trained
    ]


def test_jobs_submitted_together_give_the_results_of_one_at_a_time(prefect_harness, tmp_path, monkeypatch):
    monkeypatch.setenv("OTPIPE_HOME", str(tmp_path / "together"))
    dataset = Path(prepare_dataset.fn(make="hopper-random", transitions=400, seed=0, episodes_per_shard=20))
    jobs = [job("iql+true", "iql", dataset, (0, 1)), job("td3bc+true", "td3bc", dataset, (0,))]
    together = outcome(run_trainings(jobs, RunnerConfig(workers=2)))

    monkeypatch.setenv("OTPIPE_HOME", str(tmp_path / "apart"))  # nothing cached: every job trains again
    dataset = Path(prepare_dataset.fn(make="hopper-random", transitions=400, seed=0, episodes_per_shard=20))
    apart = [outcome(run_trainings([j], RunnerConfig(workers=1)))[0] for j in jobs]

    assert [[seed for seed, _, _ in runs] for runs in together] == [[0, 1], [0]]
    for runs_together, runs_apart in zip(together, apart):
        for (seed, params, evaluation), (seed_apart, params_apart, evaluation_apart) in zip(runs_together, runs_apart):
            assert seed == seed_apart and params.keys() == params_apart.keys()
            for key in params:
                np.testing.assert_allclose(params[key], params_apart[key], rtol=1e-6, atol=1e-7, err_msg=key)
            assert evaluation["returns"] == evaluation_apart["returns"]
