"""Progress of long steps in the Prefect log: done/total, rate, ETA and the latest score.

A training reports after each chunk of updates and a labelling after each shard, but a
line goes to the log at most every `every_s` seconds (and at the end), so a long run
shows a steady heartbeat, not a flood. The rate is over the last `window` lines, not
since the start: a pause, or minutes of compiling at the start, leave the ETA once
they are that far back.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable


def _duration(seconds: float) -> str:
    seconds = int(max(seconds, 0))
    return (
        f"{seconds // 3600}h{seconds % 3600 // 60:02d}m" if seconds >= 3600 else f"{seconds // 60}m{seconds % 60:02d}s"
    )


class ProgressLog:
    def __init__(
        self,
        what: str,
        total: int,
        unit: str,
        log: Callable[[str], None] | None = None,
        every_s: float = 30.0,
        window: int = 10,
    ):
        self.what, self.total, self.unit, self.every_s = what, total, unit, every_s
        self.log = log or _prefect_log
        self.last_line = -float("inf")
        # (time, done) of the last `window` lines; a resumed run starts part-way, so its
        # rate counts from its own first report
        self.lines: deque[tuple[float, int]] = deque(maxlen=window)

    def update(self, done: int, note: str = "") -> None:
        now = time.monotonic()
        if now - self.last_line < self.every_s and done < self.total:
            return
        self.last_line = now
        since, done_then = self.lines[0] if self.lines else (now, done)
        self.lines.append((now, done))
        elapsed = now - since
        rate = (done - done_then) / elapsed if elapsed > 0 and done > done_then else None
        eta = f", ETA {_duration((self.total - done) / rate)}" if rate and done < self.total else ""
        speed = (
            f" ({rate:,.0f} {self.unit}/s)" if rate and rate >= 10 else f" ({rate:.2g} {self.unit}/s)" if rate else ""
        )
        self.log(f"{self.what}: {done:,}/{self.total:,} {self.unit}{speed}{eta}{', ' + note if note else ''}")


def _prefect_log(line: str) -> None:
    from prefect import get_run_logger
    from prefect.exceptions import MissingContextError

    try:
        get_run_logger().info(line)
    except MissingContextError:  # called outside a flow or task run (a test, a script)
        print(line, flush=True)
