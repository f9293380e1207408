"""New log files staged as one dataset, numbered after the store's latest version.

The relabel steps that read or change the inbox and the versioned store are not
tasks: they run every time, under the store's lock, in `otpipe.relabel.ingest`,
which calls `stage_logs` and the labelling tasks for the new episodes.
"""

from __future__ import annotations

from pathlib import Path

from tasks.caching import cached_step


@cached_step("stage_logs", task_run_name="stage {first_episode_id}+")
def stage_logs(out: Path, files: list[Path], base: Path, first_episode_id: int, episodes_per_shard: int) -> str:
    """The new files' episodes as one dataset, numbered from `first_episode_id`; `base` is
    the folder of the version they will follow."""
    from otpipe.data.schema import read_meta
    from otpipe.relabel import stage_logs as stage

    if not out.exists():
        stage(files, read_meta(base), first_episode_id, out, episodes_per_shard)
    return str(out)
