"""benchmark-grid: datasets x methods x seeds in one run, reported in the published tables' layout.

Every dataset of the grid runs label-and-train's steps (`prepare_methods`: the same
cached tasks, so a cell label-and-train already computed is a cache hit); then all
trainings of all datasets are submitted together to the configured runner, the
seeds of each training in one compiled program.  An interrupted grid resumes where it
stopped: finished steps are cached, unfinished trainings continue from their
checkpoints.  A failed cell is reported as failed; the others go on; a dataset that
cannot be made or labelled (an AntMaze one before its controller is shipped, a broken
folder) is reported with its error and its row left out.

MLflow: a parent run per grid run, a nested run per dataset, per method, per seed.
The report (tables, figure, score curves, results.json) goes to a report folder of
this run, to the parent run and to the Prefect UI as a markdown artifact.
"""

from __future__ import annotations

import time
from pathlib import Path

from prefect import flow

from flows.label_and_train import config_run_name, prepare_methods, publish_to_prefect
from flows.record import flow_run_id, read_history, record_method, start_flow_run
from flows.steps import dataset_step, run_trainings
from flows.tracking import code_tags
from otpipe import workspace
from otpipe.config import load_grid, resolve_config
from otpipe.data.info import behaviour_score
from otpipe.data.schema import read_meta
from otpipe.devices import cpu_seconds
from otpipe.grid_report import write_grid_report

DEFAULT_GRID = "conf/grid-cpu.yaml"


def score_curves(runs) -> dict[str, list[list[float]]]:
    """Per seed, `[step, normalized score]` of the evaluations made during training."""
    curves = {}
    for seed, run_dir, _ in runs:
        points = [
            [r["step"], r["eval/normalized_score"]] for r in read_history(Path(run_dir)) if "eval/normalized_score" in r
        ]
        if points:
            curves[f"seed{seed}"] = points
    return curves


def trained_before(runs, t0: float) -> bool:
    """Whether every seed's training finished before `t0`: found in the cache by this run."""
    return all((Path(run_dir) / "run.json").stat().st_mtime < t0 for _, run_dir, _ in runs)


@flow(name="benchmark-grid", log_prints=True, flow_run_name=config_run_name("benchmark-grid"))
def benchmark_grid(config: str = DEFAULT_GRID, overrides: dict | None = None) -> dict:
    """Run every dataset x method x seed of the grid config and render its report."""
    config_file = resolve_config(config)
    grid = load_grid(config_file, overrides)  # every dataset's pipeline checked before any work
    experiment = f"otpipe/{grid.name}"
    tracker, parent = start_flow_run("benchmark-grid", experiment, config_file, grid.model_dump())
    try:
        t0, cpu0 = time.time(), cpu_seconds()
        prepared, failed_datasets = [], []
        for spec, cfg in grid.cells():
            try:
                dataset = dataset_step(cfg)
                print(
                    f"{spec.name}: dataset ready ({read_meta(dataset).transitions:,} transitions); "
                    "experts and labels next"
                )
                prepared.append((spec, cfg, dataset, prepare_methods(cfg, dataset, name_prefix=f"{spec.name}/")))
            except Exception as exc:  # a dataset that cannot be made or labelled costs its own row only
                error = f"{type(exc).__name__}: {exc}"
                print(f"{spec.name}: failed before training, its cells are left out: {error}")
                failed_datasets.append({"dataset": spec.name, "error": error})
        jobs = [job for *_, planned in prepared for job, _ in planned]
        print(f"{len(jobs)} trainings submitted ({time.time() - t0:.0f} s of data and labels)")
        outcomes = iter(run_trainings(jobs, grid.runner, fail_fast=False))

        report_dir = workspace.new_report_dir(grid.name, flow_run_id())
        results = {
            "grid": grid.name,
            "budget": grid.budget,
            "config_file": str(config_file),
            "mlflow_run_id": parent,
            "prefect_flow_run_id": flow_run_id(),
            "date": time.strftime("%Y-%m-%d %H:%M:%S"),
            "commit": code_tags().get("mlflow.source.git.commit"),
            "tables": list(grid.tables),
            "cells": [],
            "failed_datasets": failed_datasets,
        }
        for spec, cfg, dataset, planned in prepared:
            meta, behaviour = read_meta(dataset), behaviour_score(dataset)
            dataset_run = tracker.start_run(
                experiment,
                spec.name,
                params={"dataset": cfg.dataset.model_dump(), "steps": cfg.steps, "seeds": cfg.seeds},
                parent_run_id=parent,
            )
            tracker.log_metrics(
                dataset_run,
                {"dataset_transitions": meta.transitions, "dataset_episodes": meta.episodes}
                | ({} if behaviour is None else {"dataset_normalized_score": behaviour}),
            )
            methods = {}
            for job, labelled in planned:
                outcome = next(outcomes)
                if outcome.error:
                    methods[job.method.name] = {"scores": [], "error": outcome.error}
                    continue
                row = record_method(
                    tracker,
                    experiment,
                    dataset_run,
                    job.method,
                    labelled,
                    list(outcome.runs),
                    cfg.steps,
                    report_dir,
                    name=job.name,
                )
                methods[job.method.name] = {
                    "scores": row["scores"],
                    "episode_lengths": row["episode_lengths"],
                    "label_quality": row["label_quality"],
                    "train_s": row["train_s"],
                    "cached": trained_before(outcome.runs, t0),
                    "curves": score_curves(outcome.runs),
                    "error": None,
                }
            tracker.end_run(dataset_run)
            results["cells"].append(
                {
                    "dataset": spec.name,
                    "published_as": spec.published_name(),
                    "behaviour": behaviour,
                    "transitions": meta.transitions,
                    "episodes": meta.episodes,
                    "steps": cfg.steps,
                    "seeds": cfg.seeds,
                    "methods": methods,
                }
            )
        results["wall_s"] = time.time() - t0
        # The work the run did, where wall time also counts the hours it waited for the CPU
        # (another job beside it at a higher priority). Only the local runner trains in this
        # process: a Dask cluster's workers' time is not seen from here.
        results["cpu_s"] = cpu_seconds() - cpu0 if grid.runner.kind == "local" else None
        for path in write_grid_report(results, grid.tables, report_dir):
            tracker.log_artifact(parent, path)
        tracker.log_artifact(parent, config_file)
        markdown = (report_dir / "report.md").read_text()
        publish_to_prefect(f"grid-{grid.name}", markdown, f"benchmark grid {grid.name}", tracker.run_url(parent))
        print(markdown)
        tracker.end_run(parent)
        return {"results": results, "report": str(report_dir / "report.md"), "mlflow_run_id": parent}
    except BaseException:
        tracker.end_run(parent, "FAILED")
        raise


def deployments(config: str = DEFAULT_GRID):
    """`benchmark-grid/cpu`, for `make serve`."""
    yield benchmark_grid.to_deployment(name="cpu", parameters={"config": config, "overrides": {}})
