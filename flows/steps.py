"""The pipeline's steps as the flows run them: each a cached task (or a subflow of them).

Written once and used by every flow (label-and-train, relabel, the benchmark grid):

- `dataset_step`: the generated or user dataset, sharded for labelling;
- `experts_step`: a method's experts (top-K of the dataset, or a demo dataset);
- `label_step`: one `label-shard` task per shard on the configured runner, then the merge;
- `train_and_evaluate`: every training job submitted at once to the configured
  runner (the seeds of a job train together), each seed evaluated as soon as its
  training is done.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from prefect import flow
from prefect.futures import as_completed

from flows.runners import task_runner
from otpipe.config import ExpertsConfig, Method, PipelineConfig, RunnerConfig
from otpipe.data.schema import shard_paths
from otpipe.labelling.label import Labeller
from otpipe.labelling.registry import labels_per_shard
from tasks.datasets import prepare_dataset, reshard_dataset
from tasks.experts import select_experts
from tasks.labels import label_shard, merge_labels
from tasks.progress import ProgressLog
from tasks.training import evaluate_policy, seed_run, train_policy


def dataset_step(cfg: PipelineConfig) -> Path:
    if cfg.dataset.make:
        return Path(
            prepare_dataset(
                make=cfg.dataset.make,
                transitions=cfg.dataset.transitions,
                seed=cfg.dataset.seed,
                episodes_per_shard=cfg.episodes_per_shard,
            )
        )
    return Path(reshard_dataset(dataset=Path(cfg.dataset.path), episodes_per_shard=cfg.episodes_per_shard))


def experts_step(dataset: Path, experts: ExpertsConfig) -> Path:
    demo = Path(experts.demo) if experts.demo else None
    name = f"select experts {'demo ' + demo.name if demo else f'top {experts.top_k}'}"
    return Path(
        select_experts.with_options(task_run_name=name)(
            dataset=dataset, top_k=experts.top_k, demo=demo, rank_by=experts.rank_by
        )
    )


@flow(name="label-shards")
def label_shards(dataset: Path, experts: Path, labeller: Labeller) -> list[str]:
    """One cached `label-shard` task per episode shard (one for the whole dataset for a
    labeller that fits to all of it), on the task runner it is given."""
    shards = shard_paths(dataset) if labels_per_shard(labeller.method) else [None]
    futures = [
        label_shard.with_options(task_run_name=f"label {labeller.method} {shard.stem if shard else 'all'}").submit(
            dataset=dataset, shard=shard, experts=experts, labeller=labeller
        )
        for shard in shards
    ]
    progress = ProgressLog(f"label {labeller.method} ({dataset.name[:8]})", len(futures), "shards", every_s=15)
    for done, _ in enumerate(as_completed(futures), start=1):
        progress.update(done)
    return [f.result() for f in futures]


def label_step(dataset: Path, experts: Path, method: Method, runner: RunnerConfig) -> Path:
    """`dataset` labelled by `method`'s labeller against `experts`."""
    labeller = Labeller(method.labeller, method.labeller_config)
    # A subflow, so that only the labelling goes to the configured runner (a Dask cluster).
    shards = label_shards.with_options(
        flow_run_name=f"label {method.labeller} {dataset.name[:8]}", task_runner=task_runner(runner)
    )
    parts = [Path(p) for p in shards(dataset, experts, labeller)]
    merge = merge_labels.with_options(task_run_name=f"merge labels {method.labeller}")
    return Path(
        merge(dataset=dataset, labels=parts, experts=experts, labeller=labeller, experts_info=method.experts.describe())
    )


@dataclasses.dataclass(frozen=True)
class TrainingJob:
    """One method's learner trained on one dataset for every seed, then evaluated."""

    name: str  # how the job shows in task names and reports: `iql+ot`, `hopper-medium/iql+ot`
    method: Method
    train_on: Path  # the labelled dataset, the source dataset, or the experts (BC)
    experts: Path | None  # the expert demos, for learners that read them besides (DemoDICE)
    steps: int
    seeds: tuple[int, ...]
    eval_episodes: int
    eval_seed: int
    eval_every: int | None = None  # evaluations during training, for a score curve
    eval_episodes_during: int = 5


def training_job(name: str, method: Method, labelled: Path, experts: Path, cfg: PipelineConfig) -> TrainingJob:
    from otpipe.agents.train import training_data

    train_on, reads_experts = training_data(method.learner, labelled, experts)
    e = cfg.evaluation
    return TrainingJob(
        name,
        method,
        train_on,
        reads_experts,
        cfg.steps,
        tuple(cfg.seeds),
        e.episodes,
        e.seed,
        e.every,
        e.episodes_during,
    )


@dataclasses.dataclass(frozen=True)
class Trained:
    """A job's outcome: `(seed, run folder, evaluation folder)` per seed, or the error."""

    runs: tuple[tuple[int, str, str], ...] = ()
    error: str | None = None


@flow(name="train-and-evaluate")
def train_and_evaluate(jobs: list[TrainingJob]) -> list[Trained]:
    """Every training submitted at once; a job's evaluations as soon as it has trained.
    A job that fails is reported as failed; the others go on."""
    trainings = {}
    for index, job in enumerate(jobs):
        seeds = ",".join(map(str, job.seeds))
        train = train_policy.with_options(
            task_run_name=f"train {job.name} seed{'s' if len(job.seeds) > 1 else ''} {seeds}"
        )
        future = train.submit(
            dataset=job.train_on,
            experts=job.experts,
            learner=job.method.learner,
            config=job.method.learner_config,
            steps=job.steps,
            seeds=list(job.seeds),
            eval_every=job.eval_every,
            eval_episodes=job.eval_episodes_during,
        )
        trainings[future] = index
    evaluations: list[list] = [[] for _ in jobs]
    errors: dict[int, str] = {}
    for future in as_completed(list(trainings)):
        index = trainings[future]
        job = jobs[index]
        try:
            trained = future.result()
        except Exception as err:  # noqa: BLE001  one failed job must not end the others
            errors[index] = f"training failed: {' '.join(str(err).split())}"
            continue
        for seed in job.seeds:
            run = seed_run(trained, seed)
            evaluate = evaluate_policy.with_options(task_run_name=f"evaluate {job.name} seed {seed}")
            evaluations[index].append(
                (seed, run, evaluate.submit(run=run, episodes=job.eval_episodes, seed=job.eval_seed + seed))
            )
    out = []
    for index, per_job in enumerate(evaluations):
        try:
            runs = tuple((seed, str(run), evaluation.result()) for seed, run, evaluation in per_job)
            out.append(Trained(runs, errors.get(index)))
        except Exception as err:  # noqa: BLE001
            out.append(Trained((), f"evaluation failed: {' '.join(str(err).split())}"))
    return out


def run_trainings(jobs: list[TrainingJob], runner: RunnerConfig, fail_fast: bool = True) -> list[Trained]:
    """Train and evaluate `jobs` on `runner`; with `fail_fast`, a failed job raises once
    the others are done (label-and-train), else it is returned as failed (the grid)."""
    name = f"train and evaluate {len(jobs)} job{'s' if len(jobs) != 1 else ''}"
    trained = train_and_evaluate.with_options(flow_run_name=name, task_runner=task_runner(runner))(jobs)
    failed = [(job.name, t.error) for job, t in zip(jobs, trained) if t.error]
    if fail_fast and failed:
        raise RuntimeError("; ".join(f"{name}: {error}" for name, error in failed))
    return trained
