"""What the flow records in MLflow after its (cached) steps: every run, cache hits too.

Plain functions, not Prefect tasks: recording must happen on every flow run, and
MLflow is reached through explicit run ids (`otpipe.tracking.Tracker`).
"""

from __future__ import annotations

import json
from pathlib import Path

from otpipe.config import NO_LABELS, MethodConfig, PipelineConfig
from otpipe.data.schema import read_dataset
from otpipe.report import plot_learning_curves, plot_longest_episode
from otpipe.tracking import Tracker

CURVE_KEYS = 4  # learning-curve panels: the first few logged losses


def read_history(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "history.jsonl").read_text().splitlines()]


def record_method(
    tracker: Tracker,
    experiment: str,
    parent: str,
    method: MethodConfig,
    labelled: Path,
    runs: list[tuple[int, Path, Path]],
    cfg: PipelineConfig,
    wall_s: float,
    report_dir: Path,
) -> dict:
    """A nested run per method (label statistics, reward plot, learning curves) and
    per seed (losses, evaluation); returns the method's row of the results table."""
    dataset = read_dataset(labelled, validate=False)
    quality = dataset.meta.extra.get("label_quality")
    params = {
        "labeller": method.labeller,
        "learner": method.learner,
        "labeller_params": cfg.labeller_params(method.labeller),
        "learner_params": cfg.learner_params(method.learner),
    }
    method_run = tracker.start_run(experiment, method.name, params=params, parent_run_id=parent)
    if quality:
        tracker.log_metrics(method_run, {f"label_{k}": v for k, v in quality.items() if v is not None})
    if method.labeller not in ("true", NO_LABELS):
        plot = plot_longest_episode(dataset, report_dir / f"{method.name}-rewards.png", method.name)
        if plot:
            tracker.log_artifact(method_run, plot)
    scores, histories = [], {}
    for seed, run_dir, eval_file in runs:
        evaluation = json.loads(eval_file.read_text())
        history = read_history(run_dir)
        seed_run = tracker.start_run(experiment, f"{method.name}/seed{seed}", params={"seed": seed, "steps": cfg.steps, "run_dir": str(run_dir)}, parent_run_id=method_run)
        tracker.log_history(seed_run, history)
        tracker.log_metrics(seed_run, {k: evaluation[k] for k in ("mean_return", "std_return", "normalized_score")}, step=cfg.steps)
        tracker.end_run(seed_run)
        scores.append(evaluation["normalized_score"])
        histories[f"seed{seed}"] = history
    keys = [k for k in histories[f"seed{runs[0][0]}"][0] if k != "step"][:CURVE_KEYS]
    tracker.log_artifact(method_run, plot_learning_curves(histories, keys, report_dir / f"{method.name}-curves.png"))
    tracker.log_metrics(method_run, {"normalized_score_mean": sum(scores) / len(scores), "wall_s": wall_s})
    tracker.end_run(method_run)
    return {"method": method.name, "scores": scores, "label_quality": quality, "wall_s": wall_s, "labelled_dataset": str(labelled)}
