"""label-and-train: dataset -> experts -> labels (mapped over shards) -> train -> evaluate -> report.

Wiring only: every step is a cached task (`flows.steps`); this flow orders
them and records what they produced in MLflow (one experiment per pipeline, a parent
run per flow run, a nested run per method and seed).  The trainings of all methods
are submitted together to the configured runner.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from prefect import flow

from flows.record import flow_run_id, record_method, start_flow_run
from flows.steps import dataset_step, experts_step, label_step, run_trainings, training_job
from flows.tracking import Tracker
from otpipe import workspace
from otpipe.config import DEFAULT_CONFIG, PipelineConfig, load_config, resolve_config
from otpipe.data.info import behaviour_score
from otpipe.data.schema import read_meta
from otpipe.io import write_text_atomic
from otpipe.report import markdown_table, plot_scores


def config_run_name(flow: str):
    """A flow run's name from its config file: `label-and-train quickstart`."""

    def name() -> str:
        from prefect.runtime import flow_run

        return f"{flow} {Path(str(flow_run.parameters.get('config', ''))).stem}"

    return name


def run_record(cfg: PipelineConfig, config_file: Path, mlflow_run: str, tracker: Tracker) -> dict:
    """What a report says about the run that made it."""
    from flows.tracking import code_tags

    tags = code_tags()
    return {
        "config_file": str(config_file),
        "config": cfg.model_dump(mode="json"),
        "steps": cfg.steps,
        "seeds": cfg.seeds,
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "otpipe": tags["otpipe.version"],
        "commit": tags.get("mlflow.source.git.commit"),
        "mlflow_run_id": mlflow_run,
        "mlflow_run_url": tracker.run_url(mlflow_run),
        "prefect_flow_run_id": flow_run_id(),
    }


def record_markdown(record: dict) -> str:
    keys = (
        "config_file",
        "steps",
        "seeds",
        "date",
        "otpipe",
        "commit",
        "mlflow_run_id",
        "mlflow_run_url",
        "prefect_flow_run_id",
    )
    return "\n".join(f"- {key}: {record[key]}" for key in keys) + "\n"


def publish_to_prefect(key: str, markdown: str, description: str, mlflow_url: str) -> None:
    """The results as a markdown artifact of the flow run, and a link to its MLflow run."""
    from prefect.artifacts import create_link_artifact, create_markdown_artifact

    key = "".join(c if c.isalnum() else "-" for c in key.lower())
    create_markdown_artifact(markdown=markdown, key=key, description=description)
    create_link_artifact(
        link=mlflow_url, link_text="the MLflow run", key=f"{key}-mlflow", description="MLflow run of this flow run"
    )


def prepare_methods(cfg: PipelineConfig, dataset: Path, name_prefix: str = "") -> list[tuple]:
    """Per method: (its training job, the dataset it is scored on).  Experts and labels
    are cached tasks, so methods that share them compute them once."""
    jobs = []
    for method in cfg.resolved():
        experts = experts_step(dataset, method.experts)
        labelled = label_step(dataset, experts, method, cfg.runner) if method.labelled else dataset
        jobs.append((training_job(name_prefix + method.name, method, labelled, experts, cfg), labelled))
    return jobs


@flow(name="label-and-train", log_prints=True, flow_run_name=config_run_name("label-and-train"))
def label_and_train(config: str = DEFAULT_CONFIG, overrides: dict | None = None) -> dict:
    """Run every (labeller, learner) pair of the pipeline config on one dataset and its experts."""
    config_file = resolve_config(config)
    cfg = load_config(config_file, overrides)  # every param checked before any work
    experiment = f"otpipe/{cfg.name}"
    tracker, parent = start_flow_run("label-and-train", experiment, config_file, cfg.model_dump())
    try:
        t0 = time.time()
        dataset = dataset_step(cfg)
        meta, behaviour = read_meta(dataset), behaviour_score(dataset)
        tracker.log_metrics(
            parent,
            {"dataset_transitions": meta.transitions, "dataset_episodes": meta.episodes, "prepare_s": time.time() - t0}
            | ({} if behaviour is None else {"dataset_normalized_score": behaviour}),
        )
        report_dir = workspace.new_report_dir(cfg.name, flow_run_id())
        planned = prepare_methods(cfg, dataset)
        trained = run_trainings([job for job, _ in planned], cfg.runner)
        results = [
            record_method(tracker, experiment, parent, job.method, labelled, list(t.runs), cfg.steps, report_dir)
            for (job, labelled), t in zip(planned, trained)
        ]
        table = markdown_table(results, behaviour)
        record = run_record(cfg, config_file, parent, tracker)
        write_text_atomic(report_dir / "results.md", table + "\n" + record_markdown(record))
        write_text_atomic(
            report_dir / "results.json",
            json.dumps({"results": results, "behaviour_score": behaviour, **record}, indent=2, allow_nan=False),
        )
        plot_scores(results, report_dir / "scores.png", behaviour, title=cfg.name)
        for artifact in ("results.md", "results.json", "scores.png"):
            tracker.log_artifact(parent, report_dir / artifact)
        tracker.log_artifact(parent, config_file)
        publish_to_prefect(
            f"{cfg.name}-results", table, f"label-and-train {cfg.name}: normalized scores", record["mlflow_run_url"]
        )
        print(table)
        tracker.end_run(parent)
        return {
            "results": results,
            "behaviour_score": behaviour,
            "mlflow_run_id": parent,
            "report": str(report_dir / "results.md"),
        }
    except BaseException:
        tracker.end_run(parent, "FAILED")
        raise
