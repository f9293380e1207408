"""Training (every seed of a learner in one task, resumable) and the final evaluation of each seed."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from tasks.caching import cached_step

LOG_EVERY = 1000  # updates per history record (and per compiled chunk)
EVALUATION_FILE = "evaluation.json"


@cached_step("train_policy")
def train_policy(
    out: Path,
    dataset: Path,
    experts: Path | None,
    learner: str,
    config: Any,
    steps: int,
    seeds: list[int],
    eval_every: int | None = None,
    eval_episodes: int = 5,
) -> str:
    """Train `learner` for every seed into `out/seed<S>/` (a run folder each), the seeds in
    one compiled program where that is faster; an unfinished folder continues from its
    checkpoints, and progress goes to the Prefect log."""
    import math

    from otpipe.agents.train import train_seeds
    from otpipe.progress import evaluation_note
    from tasks.progress import ProgressLog

    if all((seed_run(out, seed) / "run.json").exists() for seed in seeds):
        return str(out)  # finished by a run that died before Prefect kept its record
    log_every = math.gcd(LOG_EVERY, eval_every) if eval_every else LOG_EVERY  # evaluations fall on a chunk's end
    progress = ProgressLog(
        f"train {learner} seeds {','.join(map(str, seeds))} ({Path(dataset).name[:8]})", steps, "updates"
    )

    def on_log(record: dict) -> None:
        done, group = record["step"], [int(seed) for seed in record["seeds"]]
        if len(group) < len(seeds):  # stacks one after another (in order): count every seed's updates
            progress.total = steps * len(seeds)
            done = steps * seeds.index(group[0]) + done * len(group)
        progress.update(done, evaluation_note(record))

    train_seeds(
        dataset,
        out,
        algo=learner,
        steps=steps,
        seeds=seeds,
        config=config,
        experts_dir=experts,
        log_every=log_every,
        eval_every=eval_every,
        eval_episodes=eval_episodes,
        on_log=on_log,
    )
    return str(out)


def seed_run(trained: str | Path, seed: int) -> Path:
    return Path(trained) / f"seed{seed}"


@cached_step("evaluate_policy")
def evaluate_policy(out: Path, run: Path, episodes: int, seed: int) -> str:
    """The run's deterministic policy rolled out `episodes` times: `out/evaluation.json`."""
    from otpipe.agents.train import evaluate_run
    from otpipe.io import write_text_atomic

    if not (out / EVALUATION_FILE).exists():
        write_text_atomic(
            out / EVALUATION_FILE, json.dumps(evaluate_run(run, episodes=episodes, seed=seed).as_dict(), indent=2)
        )
    return str(out)


def read_evaluation(evaluated: str | Path) -> dict:
    return json.loads((Path(evaluated) / EVALUATION_FILE).read_text())
