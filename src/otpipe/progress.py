"""Progress of long steps as log lines: done/total, rate, ETA and the latest score.

A training reports after each chunk of updates and a labelling after each shard, but a
line goes to the log at most every `every_s` seconds (and at the end), so a long run
shows a steady heartbeat, not a flood. The rate is over the last `window` lines, not
since the start: a pause, or minutes of compiling at the start, leave the ETA once
they are that far back. A total not known yet (0 or None) gives lines of done alone.

The lines go to a `log` callable: in the tasks the Prefect run's logger
(`tasks.progress`), in the CLI off a terminal the console.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Mapping


def _duration(seconds: float) -> str:
    seconds = int(max(seconds, 0))
    return (
        f"{seconds // 3600}h{seconds % 3600 // 60:02d}m" if seconds >= 3600 else f"{seconds // 60}m{seconds % 60:02d}s"
    )


class ProgressLog:
    def __init__(
        self,
        what: str,
        total: int | None,
        unit: str,
        log: Callable[[str], None] = print,
        every_s: float = 30.0,
        window: int = 10,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.what, self.total, self.unit, self.every_s = what, total, unit, every_s
        # A clock of its own, not `time.monotonic` read at each call: a test gives it a fake
        # clock without patching the time module, whose monotonic every asyncio loop in the
        # process (Prefect's among them) reads too
        self.log, self.clock = log, clock
        self.done = 0  # the last count reported
        self.last_line = -float("inf")
        # (time, done) of the last `window` lines; a resumed run starts part-way, so its
        # rate counts from its own first report
        self.lines: deque[tuple[float, int]] = deque(maxlen=window)

    def update(self, done: int, note: str = "") -> None:
        self.done = done
        now = self.clock()
        finished = bool(self.total) and done >= self.total
        if now - self.last_line < self.every_s and not finished:
            return
        self.last_line = now
        since, done_then = self.lines[0] if self.lines else (now, done)
        self.lines.append((now, done))
        elapsed = now - since
        rate = (done - done_then) / elapsed if elapsed > 0 and done > done_then else None
        eta = f", ETA {_duration((self.total - done) / rate)}" if rate and self.total and not finished else ""
        speed = (
            f" ({rate:,.0f} {self.unit}/s)" if rate and rate >= 10 else f" ({rate:.2g} {self.unit}/s)" if rate else ""
        )
        of = f"/{self.total:,}" if self.total else ""
        self.log(f"{self.what}: {done:,}{of} {self.unit}{speed}{eta}{', ' + note if note else ''}")


def evaluation_note(record: Mapping) -> str:
    """A training progress line's note: each seed's latest score (a training's `on_log`
    record carries them as `last_scores`), or nothing before the first evaluation."""
    scores = [f"{v:.1f}" for v in record.get("last_scores", {}).values() if v is not None]
    return f"last evaluation {', '.join(scores)}" if scores else ""
