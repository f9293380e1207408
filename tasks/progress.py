"""Progress lines of the tasks (`otpipe.progress.ProgressLog`) go to the Prefect run's log."""

from __future__ import annotations

from otpipe import progress


class ProgressLog(progress.ProgressLog):
    def __init__(self, *args, **kwargs):
        kwargs.setdefault("log", _prefect_log)
        super().__init__(*args, **kwargs)


def _prefect_log(line: str) -> None:
    from prefect import get_run_logger
    from prefect.exceptions import MissingContextError

    try:
        get_run_logger().info(line)
    except MissingContextError:  # called outside a flow or task run (a test, a script)
        print(line, flush=True)
