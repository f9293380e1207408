"""relabel: new log files in a pipeline's inbox -> labelled -> the next version of its labelled dataset.

Wiring only (the logic is `otpipe.relabel`).  Under the store's lock: version 1 is
the pipeline's labelled dataset (the label-and-train tasks, so usually a cache
hit); then the inbox is taken, the new files' episodes are staged and labelled
against the pipeline's experts with its labeller config, and committed as one new
version.  With `retrain` the learner of the relabel method then trains on it.
Every run is recorded in MLflow (experiment `otpipe/<pipeline>`).

Deployments (`make serve`): `relabel/scheduled` on a cron schedule
(`$OTPIPE_RELABEL_CRON`, hourly by default) and `relabel/on-new-logs`, which the
event `otpipe.logs.arrived` (from `otpipe logs push` / `otpipe logs watch`) runs
with the config file the event names.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import tasks  # noqa: F401  first: its Prefect defaults only count before Prefect reads its settings
from prefect import flow
from prefect.events import DeploymentEventTrigger

from otpipe import workspace
from otpipe.config import PipelineConfig, load_config
from otpipe.data.schema import META_FILE
from otpipe.data.versions import next_episode_id
from otpipe.events import INBOX_RESOURCE, LOGS_ARRIVED
from otpipe.relabel import REWARD_LABELLER, Intake, describe, labels_basis, pipeline_inbox, pipeline_store, relabel_method, result_of
from otpipe.tracking import Tracker
from flows.label_and_train import DEFAULT_CONFIG, dataset_step, flow_run_tags, label_step, resolve_config, train_step
from tasks.caching import run_cached
from tasks.data import select_experts_task
from tasks.record import record_relabel
from tasks.relabel import archive_inbox, commit_version, create_first_version, stage_logs_task, take_inbox_task

DEFAULT_CRON = "0 * * * *"
LOCK_TIMEOUT_S = 3600.0  # a run waits this long for another one on the same store


def experts_step(cfg: PipelineConfig, dataset: Path) -> Path:
    demo = Path(cfg.experts.demo) if cfg.experts.demo else None
    return Path(run_cached(select_experts_task, dataset=dataset, top_k=None if demo else cfg.experts.top_k, demo=demo, rank_by=cfg.experts.rank_by))


@flow(name="relabel", log_prints=True)
def relabel(config: str = DEFAULT_CONFIG, overrides: dict | None = None, retrain: bool | None = None) -> dict:
    """Append the pipeline's new inbox files, labelled, as the next version of its labelled dataset."""
    config_file = resolve_config(config)
    cfg = load_config(config_file, overrides)
    method = relabel_method(cfg)
    retrain = cfg.relabel.retrain if retrain is None else retrain
    inbox, store = pipeline_inbox(cfg), pipeline_store(cfg)
    tracker = Tracker()
    experiment = f"otpipe/{cfg.name}"
    params = {"config_file": str(config_file), "method": method.name, "labeller_params": cfg.labeller_params(method), "inbox": str(inbox.root), "store": str(store.root), "retrain": retrain}
    parent = tracker.start_run(experiment, f"relabel {time.strftime('%Y-%m-%d %H:%M:%S')}", params=params, tags={"config_file": str(config_file), "otpipe.flow": "relabel", **flow_run_tags()})
    try:
        dataset = dataset_step(cfg)
        experts = experts_step(cfg, dataset)
        with store.lock(LOCK_TIMEOUT_S):
            store.clean_stale()
            if store.latest() is None:
                create_first_version(str(store.root), label_step(dataset, experts, method, cfg), labels_basis(cfg))
            store.check_basis(labels_basis(cfg))
            intake = Intake.from_dict(take_inbox_task(str(inbox.root), str(store.root), cfg.relabel.settle_s, method.labeller == REWARD_LABELLER))
            committed = None
            if intake.new:
                latest = store.latest_path()
                staged = Path(run_cached(
                    stage_logs_task, files=[Path(r["path"]) for r in intake.new], base=latest / META_FILE,
                    first_episode_id=next_episode_id(latest), episodes_per_shard=cfg.episodes_per_shard,
                ))
                labelled = label_step(staged, experts, method, cfg)
                committed = Path(commit_version(str(store.root), labelled, {"flow_run": flow_run_tags()}))
            archive_inbox(str(inbox.root), intake.as_dict())
        result = result_of(store, intake, committed)
        print(describe(result))
        record_relabel(tracker, parent, result)
        if retrain and committed is not None:
            report_dir = workspace.subdir("reports", cfg.name, f"relabel-v{result.version:04d}")
            train_step(tracker, parent, method, committed, experts, cfg, time.time(), report_dir)
        tracker.end_run(parent)
        return {**result.as_dict(), "mlflow_run_id": parent}
    except BaseException:
        tracker.end_run(parent, "FAILED")
        raise


def logs_arrived_trigger() -> DeploymentEventTrigger:
    """Run on every `otpipe.logs.arrived` event, with the config file it names."""
    return DeploymentEventTrigger(
        name="relabel when logs arrive",
        expect={LOGS_ARRIVED},
        match={"prefect.resource.id": f"{INBOX_RESOURCE}*"},
        parameters={"config": "{{ event.payload.config }}"},
    )


def deployments(config: str = DEFAULT_CONFIG):
    """`relabel/scheduled` and `relabel/on-new-logs`, for `flows.serve`."""
    cron = os.environ.get("OTPIPE_RELABEL_CRON") or DEFAULT_CRON
    yield relabel.to_deployment(name="scheduled", cron=cron, parameters={"config": config})
    yield relabel.to_deployment(name="on-new-logs", triggers=[logs_arrived_trigger()], parameters={"config": config})


def main() -> None:
    parser = argparse.ArgumentParser(description="Run the relabel flow once, locally.")
    parser.add_argument("--config", default=DEFAULT_CONFIG)
    parser.add_argument("--retrain", action="store_true", default=None)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=JSON", help="override, e.g. --set relabel.settle_s=0")
    args = parser.parse_args()
    overrides = {k: json.loads(v) for k, v in (item.split("=", 1) for item in args.set)}
    print(json.dumps(relabel(args.config, overrides, args.retrain), indent=2, default=str))


if __name__ == "__main__":
    main()
