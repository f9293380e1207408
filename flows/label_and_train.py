"""label-and-train: dataset -> experts -> labels (mapped over shards) -> train -> evaluate -> report.

Wiring only: every step is a cached task in `tasks/`; this flow orders them and
records what they produced in MLflow (one experiment per pipeline, a parent run per
flow run, a nested run per method and seed).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import tasks  # noqa: F401  first: its Prefect defaults only count before Prefect reads its settings
from prefect import flow

from otpipe import workspace
from otpipe.agents.train import check_labeller, training_data
from otpipe.config import NO_LABELS, MethodConfig, PipelineConfig, load_config
from otpipe.data.info import behaviour_score
from otpipe.data.schema import read_meta, shard_paths
from otpipe.io import write_text_atomic
from otpipe.labelling.registry import labels_per_shard
from otpipe.report import markdown_table, plot_scores
from otpipe.tracking import Tracker
from tasks.caching import run_cached, submit_cached
from tasks.record import record_method
from tasks.runners import task_runner
from tasks.data import prepare_dataset, reshard_dataset, select_experts_task
from tasks.label import label_shard, merge_labels
from tasks.train import evaluate_policy, train_policy

DEFAULT_CONFIG = "conf/quickstart.yaml"
REPO_ROOT = Path(__file__).resolve().parents[1]


def resolve_config(config: str | Path) -> Path:
    """`config` as given, or relative to the repo root when the working directory
    (a served or worker-run flow's is not necessarily the checkout) does not have it."""
    path = Path(config)
    if path.is_absolute() or path.exists() or not (REPO_ROOT / path).exists():
        return path
    return REPO_ROOT / path


def flow_run_tags() -> dict:
    """Links from the MLflow parent run back to the Prefect flow run (and deployment)."""
    from prefect.runtime import deployment, flow_run

    tags = {"prefect.flow_run_id": flow_run.id, "prefect.flow_run_name": flow_run.name, "prefect.deployment": deployment.name}
    return {k: v for k, v in tags.items() if v}


def dataset_step(cfg: PipelineConfig) -> Path:
    if cfg.dataset.make:
        return Path(run_cached(prepare_dataset, make=cfg.dataset.make, transitions=cfg.dataset.transitions, seed=cfg.dataset.seed, episodes_per_shard=cfg.episodes_per_shard))
    return Path(run_cached(reshard_dataset, dataset=Path(cfg.dataset.path), episodes_per_shard=cfg.episodes_per_shard))


@flow(name="label-shards")
def label_shards(dataset: Path, experts: Path, method: str, params: dict) -> list[str]:
    """One cached `label-shard` task per episode shard (one for the whole dataset for a
    labeller that fits to all of it), on the task runner it is given."""
    shards = shard_paths(dataset) if labels_per_shard(method) else [None]
    futures = [submit_cached(label_shard, dataset=dataset, shard=shard, experts=experts, method=method, params=params) for shard in shards]
    return [f.result() for f in futures]


def label_step(dataset: Path, experts: Path, method: MethodConfig, cfg: PipelineConfig) -> Path:
    params = cfg.labeller_params(method)
    # A subflow, so that only the labelling goes to the configured runner (a Dask cluster).
    shards = label_shards.with_options(task_runner=task_runner(cfg.runner))
    labels = [Path(p) for p in shards(dataset, experts, method.labeller, params)]
    return Path(run_cached(merge_labels, dataset=dataset, labels=labels, experts=experts, method=method.labeller, params=params))


def train_step(tracker: Tracker, parent: str, method: MethodConfig, labelled: Path, experts: Path, cfg: PipelineConfig, start: float, report_dir: Path) -> dict:
    """Train and evaluate `method`'s learner for every seed; record it as a nested MLflow run."""
    train_on, reads_experts = training_data(method.learner, labelled, experts)
    runs = []
    for seed in cfg.seeds:
        run_dir = Path(run_cached(train_policy, dataset=train_on, experts=reads_experts, algo=method.learner, params=cfg.learner_params(method), steps=cfg.steps, seed=seed))
        eval_file = Path(run_cached(evaluate_policy, run=run_dir, episodes=cfg.evaluation.episodes, seed=cfg.evaluation.seed + seed))
        runs.append((seed, run_dir, eval_file))
    return record_method(tracker, f"otpipe/{cfg.name}", parent, method, labelled, runs, cfg, time.time() - start, report_dir)


@flow(name="label-and-train", log_prints=True)
def label_and_train(config: str = DEFAULT_CONFIG, overrides: dict | None = None) -> dict:
    """Run every (labeller, learner) pair of the pipeline config on one dataset and its experts."""
    config_file = resolve_config(config)
    cfg = load_config(config_file, overrides)
    for method in cfg.methods:  # before any work, not after the methods before it have trained
        check_labeller(method.learner, labelled=method.labeller != NO_LABELS)
    tracker = Tracker()
    experiment = f"otpipe/{cfg.name}"
    parent = tracker.start_run(experiment, f"label-and-train {time.strftime('%Y-%m-%d %H:%M:%S')}", params=cfg.model_dump(), tags={"config_file": str(config_file), **flow_run_tags()})
    try:
        t0 = time.time()
        dataset = dataset_step(cfg)
        experts = Path(run_cached(select_experts_task, dataset=dataset, top_k=None if cfg.experts.demo else cfg.experts.top_k, demo=Path(cfg.experts.demo) if cfg.experts.demo else None, rank_by=cfg.experts.rank_by))
        meta, behaviour = read_meta(dataset), behaviour_score(dataset)
        tracker.log_metrics(parent, {"dataset_transitions": meta.transitions, "dataset_episodes": meta.episodes, "prepare_s": time.time() - t0}
                            | ({} if behaviour is None else {"dataset_normalized_score": behaviour}))
        report_dir = workspace.subdir("reports", cfg.name)
        results = []
        for method in cfg.methods:
            start = time.time()
            labelled = label_step(dataset, experts, method, cfg) if method.labeller != NO_LABELS else dataset
            results.append(train_step(tracker, parent, method, labelled, experts, cfg, start, report_dir))
        table = markdown_table(results, behaviour)
        write_text_atomic(report_dir / "results.md", table)
        write_text_atomic(report_dir / "results.json", json.dumps({"results": results, "behaviour_score": behaviour}, indent=2))
        plot_scores(results, report_dir / "scores.png", behaviour, title=cfg.name)
        for artifact in ("results.md", "results.json", "scores.png"):
            tracker.log_artifact(parent, report_dir / artifact)
        tracker.log_artifact(parent, config_file)
        print(table)
        tracker.end_run(parent)
        return {"results": results, "behaviour_score": behaviour, "mlflow_run_id": parent, "report": str(report_dir / "results.md")}
    except BaseException:
        tracker.end_run(parent, "FAILED")
        raise


def main() -> None:
    parser = argparse.ArgumentParser(description="Run the label-and-train flow once, locally.")
    parser.add_argument("--config", default=DEFAULT_CONFIG)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=JSON", help="override, e.g. --set steps=2000")
    args = parser.parse_args()
    overrides = {k: json.loads(v) for k, v in (item.split("=", 1) for item in args.set)}
    start = time.time()
    out = label_and_train(args.config, overrides)
    print_results(out["results"], time.time() - start, out["report"], out["behaviour_score"])


def print_results(results: list[dict], total_s: float, report: str, behaviour: float | None = None) -> None:
    from rich.console import Console
    from rich.table import Table

    from otpipe.report import COLUMNS, result_rows

    table = Table(title=f"label-and-train ({total_s:.0f} s in all)")
    for column in COLUMNS:
        table.add_column(column, justify="left" if column == "method" else "right")
    for row in result_rows(results, behaviour):
        table.add_row(*row)
    console = Console(width=None if sys.stdout.isatty() else 140)  # a log file gets the table unwrapped
    console.print(table)
    console.print(f"report: {report} (plot: scores.png beside it); MLflow UI: make ui")


if __name__ == "__main__":
    main()
