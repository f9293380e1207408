"""Prefect tasks: thin adapters from (paths, typed configs) to the library's step functions.

Each cached task (`caching.cached_step`) writes its output folder `out`, named by
its cache key, and returns it; `task.fn(**inputs)` runs the step without Prefect.
A folder that is already there was completed by a run that died before Prefect
stored its record, so it is returned as it is (folders appear whole, by rename);
training is the exception: its folder fills while it trains, and an unfinished
one continues from its checkpoints.

The relabel steps that read or change the inbox and the versioned store are not
tasks: they run every time, under the store's lock, in `otpipe.relabel.ingest`,
which calls `stage_logs` and the labelling tasks for the new episodes.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from otpipe.pipeline.caching import cached_step

LABELS_FILE = "labels.parquet"
LOG_EVERY = 1000  # updates per history record (and per compiled chunk)
EVALUATION_FILE = "evaluation.json"


# ---------------------------------------------------------------- data and experts


@cached_step("prepare_dataset", code=["otpipe.data.generate"], task_run_name="make {make} ({transitions} transitions)")
def prepare_dataset(out: Path, make: str, transitions: int | None, seed: int, episodes_per_shard: int) -> str:
    """Generate the named dataset (once per name, size, seed and code) and return its folder."""
    from otpipe.data.generate import default_transitions, make_dataset
    from otpipe.pipeline.progress import ProgressLog

    if not out.exists():  # 1M AntMaze transitions take minutes: the log shows how far
        progress = ProgressLog(f"make {make}", transitions or default_transitions(make), "transitions")
        done = 0

        def on_progress(n: int) -> None:
            nonlocal done
            done += n
            progress.update(done)

        make_dataset(
            make,
            out,
            transitions=transitions,
            seed=seed,
            episodes_per_shard=episodes_per_shard,
            on_progress=on_progress,
        )
    return str(out)


@cached_step("reshard_dataset", code=["otpipe.data.schema"], task_run_name="reshard {dataset}")
def reshard_dataset(out: Path, dataset: Path, episodes_per_shard: int) -> str:
    """A user's dataset copied into the workspace, sharded the way labelling maps over it."""
    from otpipe.data.schema import read_dataset, write_dataset

    if not out.exists():
        source = read_dataset(dataset)
        write_dataset(out, source.table, source.meta, episodes_per_shard=episodes_per_shard)
    return str(out)


@cached_step("select_experts", code=["otpipe.data.experts"])
def select_experts(out: Path, dataset: Path, top_k: int | None, demo: Path | None, rank_by: str) -> str:
    """The expert demos as a dataset: the top-K episodes of `dataset`, or the `demo` dataset."""
    from otpipe.data.experts import ExpertSpec
    from otpipe.data.experts import select_experts as select
    from otpipe.data.schema import read_dataset, write_dataset

    if not out.exists():
        experts = select(
            read_dataset(dataset), ExpertSpec(top_k=None if demo else top_k, demo_path=demo, rank_by=rank_by)
        )
        write_dataset(out, experts.table, experts.meta)
    return str(out)


# ---------------------------------------------------------------- labels


@cached_step("label_shard", code=["otpipe.labelling.label"])
def label_shard(out: Path, dataset: Path, shard: Path | None, experts: Path, labeller: Any) -> str:
    """The labels of one shard's rows (every row for `shard=None`): `out/labels.parquet`."""
    from otpipe.data.schema import read_dataset
    from otpipe.labelling.label import label_shard as label
    from otpipe.labelling.label import write_label_table

    if not (out / LABELS_FILE).exists():
        write_label_table(label(dataset, shard, read_dataset(experts), labeller), out / LABELS_FILE)
    return str(out)


@cached_step("merge_labels", code=["otpipe.labelling.label"])
def merge_labels(out: Path, dataset: Path, labels: list[Path], experts: Path, labeller: Any, experts_info: dict) -> str:
    """The labelled dataset: `dataset`'s rows with `reward` = the labels (+ `true_reward`)."""
    import pyarrow.parquet as pq

    from otpipe.labelling.label import merge_labels as merge

    if not out.exists():
        merge(
            dataset,
            [pq.read_table(Path(p) / LABELS_FILE) for p in labels],
            out,
            labeller,
            {**experts_info, "dataset": str(experts)},
        )
    return str(out)


# ---------------------------------------------------------------- train and evaluate


@cached_step("train_policy", code=["otpipe.agents.train"])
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
    from otpipe.pipeline.progress import ProgressLog

    if all((seed_run(out, seed) / "run.json").exists() for seed in seeds):
        return str(out)  # finished by a run that died before Prefect kept its record
    log_every = math.gcd(LOG_EVERY, eval_every) if eval_every else LOG_EVERY  # evaluations fall on a chunk's end
    progress = ProgressLog(
        f"train {learner} seeds {','.join(map(str, seeds))} ({Path(dataset).name[:8]})", steps, "updates"
    )

    def on_log(record: dict) -> None:
        scores = [f"{v:.1f}" for v in record["last_scores"].values() if v is not None]
        done = record["step"]
        if len(record["seeds"]) < len(seeds):  # one seed at a time: count the updates of all of them
            progress.total = steps * len(seeds)
            done += steps * seeds.index(int(next(iter(record["seeds"]))))
        progress.update(done, f"last evaluation {', '.join(scores)}" if scores else "")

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


@cached_step("evaluate_policy", code=["otpipe.agents.train"])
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


# ---------------------------------------------------------------- relabel


@cached_step("stage_logs", code=["otpipe.relabel"], task_run_name="stage {first_episode_id}+")
def stage_logs(out: Path, files: list[Path], base: Path, first_episode_id: int, episodes_per_shard: int) -> str:
    """The new files' episodes as one dataset, numbered from `first_episode_id`; `base` is
    the folder of the version they will follow."""
    from otpipe.data.schema import read_meta
    from otpipe.relabel import stage_logs as stage

    if not out.exists():
        stage(files, read_meta(base), first_episode_id, out, episodes_per_shard)
    return str(out)
