"""Training and evaluation steps."""

from __future__ import annotations

import json
from pathlib import Path

from prefect import task

from otpipe.agents.train import evaluate_run, train
from otpipe.io import write_text_atomic
from tasks.caching import CACHED, artifact_dir, remember_sources


@task(name="train-policy", **CACHED)
def train_policy(dataset: Path, algo: str, params: dict, steps: int, seed: int, experts: Path | None = None) -> str:
    """Train `algo` on `dataset` (and `experts`, for learners that read them besides);
    resumes from its checkpoints after a crash."""
    out = artifact_dir(train_policy, dict(dataset=dataset, algo=algo, params=params, steps=steps, seed=seed, experts=experts))
    if not (out / "run.json").exists():
        # The folder exists while training (checkpoints); run.json marks it finished,
        # and an unfinished one resumes from its last checkpoint.
        train(dataset, out, algo=algo, steps=steps, seed=seed, config=params, experts_dir=experts)
    return str(out)


@task(name="evaluate-policy", **CACHED)
def evaluate_policy(run: Path, episodes: int, seed: int) -> str:
    out = artifact_dir(evaluate_policy, dict(run=run, episodes=episodes, seed=seed))
    if not (out / "evaluation.json").exists():
        result = evaluate_run(run, episodes=episodes, seed=seed)
        write_text_atomic(out / "evaluation.json", json.dumps(result.as_dict(), indent=2))
    return str(out / "evaluation.json")


remember_sources(train_policy, evaluate_policy)
