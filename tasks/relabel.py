"""Relabel steps: take the inbox, stage the new episodes, commit a version, archive.

Labelling goes through `tasks.label` (the cached shard tasks of label-and-train).
Staging is cached by the files' contents like every other artifact; the steps that
read or change the inbox and the store run every time.  The flow holds the store's
lock around all of them.
"""

from __future__ import annotations

from pathlib import Path

from prefect import task
from prefect.cache_policies import NO_CACHE

from otpipe.data.inbox import Inbox
from otpipe.data.schema import read_meta
from otpipe.data.versions import VersionedDataset
from otpipe.relabel import Intake, archive_taken, commit_labelled, now_iso, stage_logs, take_inbox
from tasks.caching import CACHED, artifact_dir, remember_sources


@task(name="take-inbox", cache_policy=NO_CACHE)
def take_inbox_task(inbox: str, store: str, settle_s: float, require_rewards: bool) -> dict:
    """New, duplicate and waiting files; broken ones are moved to quarantine."""
    return take_inbox(Inbox(Path(inbox)), VersionedDataset(Path(store)), settle_s, require_rewards).as_dict()


@task(name="stage-logs", **CACHED)
def stage_logs_task(files: list[Path], base: Path, first_episode_id: int, episodes_per_shard: int) -> str:
    """The new files' episodes as one dataset, numbered from `first_episode_id`;
    `base` is the `dataset.json` of the version they will follow."""
    out = artifact_dir(stage_logs_task, dict(files=files, base=base, first_episode_id=first_episode_id, episodes_per_shard=episodes_per_shard))
    if not out.exists():
        stage_logs(files, read_meta(base.parent), first_episode_id, out, episodes_per_shard)
    return str(out)


@task(name="create-first-version", cache_policy=NO_CACHE)
def create_first_version(store: str, labelled: Path, basis: dict) -> str:
    """Version 1 of the store: the pipeline's labelled dataset."""
    return str(VersionedDataset(Path(store)).create(labelled, {"created_at": now_iso(), "from": str(labelled)}, basis))


@task(name="commit-version", cache_policy=NO_CACHE)
def commit_version(store: str, labelled: Path, extra: dict) -> str:
    """The commit: the next version, the store's latest plus the labelled new episodes."""
    return str(commit_labelled(VersionedDataset(Path(store)), labelled, extra))


@task(name="archive-inbox", cache_policy=NO_CACHE)
def archive_inbox(inbox: str, intake: dict) -> list[str]:
    return [str(p) for p in archive_taken(Inbox(Path(inbox)), Intake.from_dict(intake))]


remember_sources(stage_logs_task)
