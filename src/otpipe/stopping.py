"""A stop request the long loops honour: Ctrl-C or SIGTERM ends a training in seconds.

A Prefect flow runs its tasks in worker threads, and on Ctrl-C (or SIGTERM, which is
how a worker cancels a flow run) the main thread gets the interrupt and then waits
for those threads to finish: a training of hours kept the process alive for hours.
So the signal also sets a process-wide flag (`on_signals` installs the handlers,
chained before whatever handled the signal before), and the loops that run long
(training, after each chunk of updates; dataset generation, every 1,000 transitions;
labelling, before each shard) check it (`check`) and stop by raising `Stopped`, a
training after saving a checkpoint at the step it reached, so that the same command
continues from there. The flag is this process's: a shard already running on a Dask
worker process runs to its end (its labels are written atomically, and cached for the
rerun).
"""

from __future__ import annotations

import signal
import socket
import threading
from collections.abc import Callable
from typing import Any

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_requested = threading.Event()
_reason: list[str] = []
_wakeup: list[socket.socket] = []  # the wakeup fd's socket pair, kept open for the process's life
_SETTLE = 0  # not a signal's number: `clear` asks the watcher to say it has read all before it
_settled = threading.Event()


class Stopped(Exception):
    """A long loop stopped because a stop was requested (a signal, or `request`)."""


def request(reason: str) -> None:
    """Ask every long loop of this process to stop at its next check."""
    _reason[:] = [reason]
    _requested.set()


def requested() -> bool:
    return _requested.is_set()


def check(where: str) -> None:
    """Raise `Stopped` (saying `where`) if a stop was requested."""
    if _requested.is_set():
        raise Stopped(f"{where}: stopped ({_reason[0] if _reason else 'requested'})")


def clear() -> None:
    """Forget a stop request (for a process that goes on after one: tests), once the
    watcher has read every signal it was given before (it would set the flag again)."""
    if _wakeup:
        _settled.clear()
        _wakeup[1].send(bytes([_SETTLE]))
        _settled.wait(10)
    _requested.clear()
    _reason.clear()


def _request_for(number: int) -> None:
    request(f"{signal.Signals(number).name} received")


def _chained(signum: int, previous: Any) -> Callable:
    def handler(number, frame):
        _request_for(number)
        if callable(previous):
            return previous(number, frame)
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise SystemExit(128 + number)  # SIG_DFL would end the process before the loops can save

    handler.otpipe_stop = True  # type: ignore[attr-defined]
    return handler


def _watch(reader: socket.socket) -> None:
    while True:
        for number in reader.recv(64):
            if number in SIGNALS:
                _request_for(number)
            elif number == _SETTLE:
                _settled.set()


def _wake_on_signals() -> None:
    """Set the flag the moment a signal arrives, whichever thread the kernel gives it to.

    Python runs a signal's handler in the main thread, and only once that thread runs
    again: one blocked on a lock (a flow waiting for its trainings) runs it when they
    end, hours later, if the kernel gave the signal to another thread.  CPython's C-level
    handler, on any thread, writes the signal's number to the wakeup fd: a thread
    reading it sets the flag at once."""
    reader, writer = socket.socketpair()
    writer.setblocking(False)
    previous = signal.set_wakeup_fd(writer.fileno(), warn_on_full_buffer=False)
    if previous != -1:
        signal.set_wakeup_fd(previous)  # someone else's (an asyncio loop's): theirs stays, without ours
        reader.close()
        writer.close()
        return
    _wakeup.extend([reader, writer])
    threading.Thread(target=_watch, args=(reader,), name="otpipe-stop-watch", daemon=True).start()


def on_signals() -> None:
    """Install the stop handlers for SIGINT and SIGTERM, once, in the main thread (a
    no-op elsewhere: only the main thread may set signal handlers)."""
    if threading.current_thread() is not threading.main_thread():
        return
    for signum in SIGNALS:
        previous = signal.getsignal(signum)
        # a signal the process was started ignoring (SIGINT in a shell's background job) stays ignored
        if previous != signal.SIG_IGN and not getattr(previous, "otpipe_stop", False):
            signal.signal(signum, _chained(signum, previous))
    if not _wakeup:
        _wake_on_signals()
