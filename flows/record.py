"""What a flow records in MLflow: its parent run, then after its (cached) steps every
run, cache hits too.

Plain functions, not Prefect tasks: recording must happen on every flow run, and
MLflow is reached through explicit run ids (`flows.tracking.Tracker`).
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

from flows.leftovers import clean_leftovers
from flows.tracking import Tracker
from otpipe import stopping
from otpipe.config import Method
from otpipe.data.schema import META_FILE, read_dataset, read_meta
from otpipe.params import config_fields
from otpipe.relabel import RelabelResult
from otpipe.report import plot_label_diagnostics, plot_learning_curves
from tasks.training import read_evaluation

CURVE_KEYS = 4  # learning-curve panels: the first few logged losses
POLICY_FILE = "policy.safetensors"
RUN_DIR_TAG = "otpipe.run_dir"
CACHED_TAG = "otpipe.cached"
FIRST_RECORDED_TAG = "otpipe.first_recorded_run_id"


def start_flow_run(flow: str, experiment: str, config_file: Path, params: dict) -> tuple[Tracker, str]:
    """The tracker and the MLflow parent run of this flow run, tagged with its config file and
    linked to the Prefect flow run; first, what a killed run left is cleaned up (its
    temporary server, its RUNNING MLflow runs), and Ctrl-C and SIGTERM (a cancelled flow
    run's) are made to stop the trainings too, not only the flow (`otpipe.stopping`)."""
    stopping.on_signals()
    tracker = Tracker()
    clean_leftovers(tracker)
    parent = tracker.start_run(
        experiment,
        f"{flow} {time.strftime('%Y-%m-%d %H:%M:%S')}",
        params=params,
        tags={"config_file": str(config_file), "otpipe.flow": flow, **flow_run_tags()},
    )
    return tracker, parent


def flow_run_tags() -> dict:
    """Links from the MLflow parent run back to the Prefect flow run (and deployment)."""
    from prefect.runtime import deployment, flow_run

    tags = {
        "prefect.flow_run_id": flow_run.id,
        "prefect.flow_run_name": flow_run.name,
        "prefect.deployment": deployment.name,
    }
    return {k: v for k, v in tags.items() if v}


def flow_run_id() -> str | None:
    from prefect.runtime import flow_run

    return flow_run.id


def read_history(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "history.jsonl").read_text().splitlines()]


def record_method(
    tracker: Tracker,
    experiment: str,
    parent: str,
    method: Method,
    labelled: Path,
    runs: list[tuple[int, str, str]],
    steps: int,
    report_dir: Path,
    name: str | None = None,
) -> dict:
    """A nested run per method (label statistics, reward plot, learning curves) and
    per seed (losses, evaluation); returns the method's row of the results table.
    `runs`: (seed, run folder, evaluation folder) per seed; `name`: the run's name
    (the method's, unless a grid prefixes its dataset)."""
    name = name or method.name
    dataset = read_dataset(labelled, validate=False)
    quality = dataset.meta.extra.get("label_quality") if method.labelled else None
    params = {
        "labeller": method.labeller,
        "learner": method.learner,
        "labeller_params": config_fields(method.labeller_config),
        "learner_params": config_fields(method.learner_config),
        "experts": method.experts.describe(),
    }
    method_run = tracker.start_run(experiment, name, params=params, parent_run_id=parent)
    if quality:
        tracker.log_metrics(method_run, {f"label_{k}": v for k, v in quality.items() if v is not None})
    if method.labelled and method.labeller != "true":
        tracker.log_artifact(
            method_run, plot_label_diagnostics(dataset, report_dir / f"{name.replace('/', '-')}-labels.png", name)
        )
    scores, histories, lengths = [], {}, {}
    for seed, run_dir, evaluated in runs:
        evaluation = read_evaluation(evaluated)
        history = read_history(Path(run_dir))
        seed_params = {**params, "seed": seed, "steps": steps, "run_dir": str(run_dir)}
        first = tracker.find_runs(experiment, f"tags.`{RUN_DIR_TAG}` = '{run_dir}' and tags.`{CACHED_TAG}` = 'false'")
        # A result a cache returned was recorded by the run that made it: this one says so
        # and links to it, and logs the final numbers only, not the whole history again.
        tags = {RUN_DIR_TAG: str(run_dir), CACHED_TAG: str(bool(first)).lower()}
        if first:
            tags[FIRST_RECORDED_TAG] = first[0].info.run_id
        seed_run = tracker.start_run(
            experiment, f"{name}/seed{seed}", params=seed_params, tags=tags, parent_run_id=method_run
        )
        tracker.log_dataset(
            seed_run,
            dataset.meta.name,
            labelled,
            Path(labelled).name,
            "training",
            {"transitions": dataset.meta.transitions, "episodes": dataset.meta.episodes},
        )
        if not first:
            tracker.log_history(seed_run, history)
            tracker.log_policy_model(seed_run, Path(run_dir) / POLICY_FILE, dataset.meta.obs_dim, dataset.meta.act_dim)
        tracker.log_metrics(
            seed_run, {k: evaluation[k] for k in ("mean_return", "std_return", "normalized_score")}, step=steps
        )
        tracker.end_run(seed_run)
        scores.append(evaluation["normalized_score"])
        lengths[f"seed{seed}"] = [int(n) for n in evaluation.get("lengths") or []]
        histories[f"seed{seed}"] = history
    keys = [k for k in histories[f"seed{runs[0][0]}"][0] if k != "step" and not k.startswith(("eval/", "time/"))][
        :CURVE_KEYS
    ]
    tracker.log_artifact(
        method_run, plot_learning_curves(histories, keys, report_dir / f"{name.replace('/', '-')}-curves.png")
    )
    # The training's own time, whether or not this run made it: a stack's seeds train
    # together, stacks one after another add up, and a resumed stack counts every stretch.
    summaries = [json.loads((Path(run_dir) / "run.json").read_text()) for _, run_dir, _ in runs]
    train_s = sum({tuple(s.get("stacked_with") or [s["seed"]]): s["train_s"] for s in summaries}.values())
    tracker.log_metrics(method_run, {"normalized_score_mean": sum(scores) / len(scores), "train_s": train_s})
    tracker.end_run(method_run)
    return {
        "method": name,
        "scores": scores,
        "episode_lengths": lengths,  # the final evaluation's, per seed
        "label_quality": quality,
        "train_s": train_s,
        "labelled_dataset": str(labelled),
    }


def record_relabel(tracker: Tracker, run_id: str, result: RelabelResult) -> None:
    """A relabel run: what it took, what it added, the labels' statistics, the version;
    the run's full summary and the version's `dataset.json` (its manifest) as artifacts."""
    intake = result.intake
    metrics = {
        "files_taken": len(intake.new),
        "files_duplicate": len(intake.duplicates),
        "files_quarantined": len(intake.quarantined),
        "files_waiting": len(intake.waiting),
        "episodes_added": result.episodes_added,
        "transitions_added": result.transitions_added,
        "version": result.version or 0,
        "new_version": int(result.new_version),
        **{f"label_{k}": v for k, v in result.labels.items()},
    }
    if result.version_path:
        meta = read_meta(result.version_path)
        metrics.update(dataset_episodes=meta.episodes, dataset_transitions=meta.transitions)
    tracker.log_metrics(run_id, metrics)
    names = lambda records: ", ".join(r["file"] for r in records)[:4000] or "-"  # noqa: E731
    tracker.set_tags(
        run_id,
        {
            "relabel.version": result.version,
            "relabel.version_path": result.version_path or "-",
            "relabel.files_taken": names(intake.new),
            "relabel.files_quarantined": names(intake.quarantined),
        },
    )
    with tempfile.TemporaryDirectory() as tmp:
        summary = Path(tmp) / "relabel.json"
        summary.write_text(json.dumps(result.as_dict(), indent=2, default=str))
        tracker.log_artifact(run_id, summary)
    if result.new_version:
        tracker.log_artifact(run_id, Path(result.version_path) / META_FILE, f"v{result.version:04d}")
