"""relabel: new log files in a pipeline's inbox -> labelled -> the next version of its labelled dataset.

Wiring only: the sequence (lock, version 1, take the inbox, stage, label, commit,
archive) is `otpipe.relabel.ingest`, run here with the cached tasks of
label-and-train as its staging and labelling steps; version 1 is the pipeline's
labelled dataset (usually a cache hit).  With `retrain` the relabel method's learner
then trains on the new version.  Every run is recorded in MLflow (experiment
`otpipe/<pipeline>`).

Deployments (`make serve`): `relabel/scheduled` on a cron schedule
(`$OTPIPE_RELABEL_CRON`, hourly by default) and `relabel/on-new-logs`, which the
event `otpipe.logs.arrived` (from `otpipe logs push` / `otpipe logs watch`) runs
with the config file the event names.
"""

from __future__ import annotations

import os
from pathlib import Path

from prefect import flow
from prefect.events import DeploymentEventTrigger

from flows.label_and_train import config_run_name
from flows.record import flow_run_tags, record_method, record_relabel, start_flow_run
from flows.steps import dataset_step, experts_step, label_step, run_trainings, training_job
from otpipe import workspace
from otpipe.config import DEFAULT_CONFIG, load_config, resolve_config
from otpipe.events import INBOX_RESOURCE, LOGS_ARRIVED
from otpipe.params import config_fields
from otpipe.relabel import REWARD_LABELLER, describe, ingest, labels_basis, pipeline_inbox, pipeline_store
from tasks.logs import stage_logs

DEFAULT_CRON = "0 * * * *"
LOCK_TIMEOUT_S = 3600.0  # a run waits this long for another one on the same store


@flow(name="relabel", log_prints=True, flow_run_name=config_run_name("relabel"))
def relabel(config: str = DEFAULT_CONFIG, overrides: dict | None = None, retrain: bool | None = None) -> dict:
    """Append the pipeline's new inbox files, labelled, as the next version of its labelled dataset."""
    config_file = resolve_config(config)
    cfg = load_config(config_file, overrides)
    method = cfg.relabel_method()
    retrain = cfg.relabel.retrain if retrain is None else retrain
    inbox, store = pipeline_inbox(cfg), pipeline_store(cfg)
    experiment = f"otpipe/{cfg.name}"
    params = {
        "config_file": str(config_file),
        "method": method.name,
        "labeller_params": config_fields(method.labeller_config),
        "inbox": str(inbox.root),
        "store": str(store.root),
        "retrain": retrain,
    }
    tracker, parent = start_flow_run("relabel", experiment, config_file, params)
    try:
        dataset = dataset_step(cfg)
        experts = experts_step(dataset, method.experts)

        def stage(files: list[Path], latest: Path, first_episode_id: int) -> Path:
            return Path(
                stage_logs(
                    files=files,
                    base=latest,
                    first_episode_id=first_episode_id,
                    episodes_per_shard=cfg.episodes_per_shard,
                )
            )

        result = ingest(
            inbox,
            store,
            stage=stage,
            label=lambda staged: label_step(staged, experts, method, cfg.runner),
            first_version=lambda: label_step(dataset, experts, method, cfg.runner),
            basis=labels_basis(cfg),
            settle_s=cfg.relabel.settle_s,
            require_rewards=method.labeller == REWARD_LABELLER,
            lock_timeout_s=LOCK_TIMEOUT_S,
            extra={"flow_run": flow_run_tags()},
        )
        print(describe(result))
        record_relabel(tracker, parent, result)
        if retrain and result.new_version:
            report_dir = workspace.subdir("reports", cfg.name, f"relabel-v{result.version:04d}")
            version = Path(result.version_path)
            [trained] = run_trainings([training_job(method.name, method, version, experts, cfg)], cfg.runner)
            record_method(tracker, experiment, parent, method, version, list(trained.runs), cfg.steps, report_dir)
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
    """`relabel/scheduled` and `relabel/on-new-logs`, for `make serve`."""
    cron = os.environ.get("OTPIPE_RELABEL_CRON") or DEFAULT_CRON
    yield relabel.to_deployment(name="scheduled", cron=cron, parameters={"config": config})
    yield relabel.to_deployment(name="on-new-logs", triggers=[logs_arrived_trigger()], parameters={"config": config})
