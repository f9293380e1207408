"""`make serve` (`python -m flows.serve`): a Prefect server at $PREFECT_API_URL, serving the deployments.

The server (SQLite under $PREFECT_HOME, which otpipe puts under $OTPIPE_HOME) is
started only when nothing answers there and binds to the URL's host (127.0.0.1 by
default).  Ctrl-C (or SIGTERM) stops the deployments and the server this process
started; a server that was already running is left alone.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
import urllib.parse

from otpipe import workspace
from otpipe.events import api_url, server_answers


def ensure_server(url: str, wait_s: float = 90.0) -> subprocess.Popen | None:
    """Start `prefect server start` for `url` unless one answers; wait until it does."""
    if server_answers(url):
        return None
    parts = urllib.parse.urlsplit(url)
    log = workspace.subdir("logs") / "prefect-server.log"
    env = {**os.environ, "PREFECT_SERVER_ANALYTICS_ENABLED": "false", "PREFECT_API_URL": url}
    with open(log, "ab") as log_file:  # the child keeps its own descriptor
        process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "prefect",
                "server",
                "start",
                "--host",
                parts.hostname or "127.0.0.1",
                "--port",
                str(parts.port or 4200),
            ],
            stdout=log_file,
            stderr=subprocess.STDOUT,
            env=env,
            start_new_session=True,  # its own process group: stopped as a whole, not by a stray signal
        )
    deadline = time.time() + wait_s
    while time.time() < deadline:
        if server_answers(url):
            return process
        if process.poll() is not None:
            raise RuntimeError(f"prefect server exited with status {process.returncode}; see {log}")
        time.sleep(0.5)
    raise RuntimeError(f"prefect server did not answer at {url} within {wait_s:.0f}s; see {log}")


def deployments():
    from flows import grid, relabel
    from flows.label_and_train import label_and_train
    from otpipe.config import DEFAULT_CONFIG

    yield label_and_train.to_deployment(name="default", parameters={"config": DEFAULT_CONFIG, "overrides": {}})
    yield from relabel.deployments(DEFAULT_CONFIG)  # relabel/scheduled, relabel/on-new-logs
    yield from grid.deployments()  # benchmark-grid/cpu


def stop_server(process: subprocess.Popen) -> None:
    """SIGTERM the server's process group, SIGKILL it if it has not gone in 30 s."""
    import signal

    try:
        os.killpg(process.pid, signal.SIGTERM)
        process.wait(timeout=30)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def main() -> None:
    import signal

    url = api_url()
    os.environ["PREFECT_API_URL"] = url
    started = ensure_server(url)
    from flows.relabel import DEFAULT_CRON

    cron = os.environ.get("OTPIPE_RELABEL_CRON") or DEFAULT_CRON
    print(
        f"Prefect server at {url} "
        f"({'started here, home ' + os.environ.get('PREFECT_HOME', '?') if started else 'already running'}); "
        f"UI at {url.removesuffix('/api')}",
        flush=True,
    )
    print(
        f"serving label-and-train/default, benchmark-grid/cpu, relabel/on-new-logs and relabel/scheduled "
        f"(cron {cron!r}: set OTPIPE_RELABEL_CRON to change it); Ctrl-C stops them"
        + (" and the server" if started else ""),
        flush=True,
    )
    signal.signal(signal.SIGTERM, _interrupt)  # `kill` stops it as Ctrl-C does, server included
    from prefect import serve

    try:
        serve(*deployments())
    except KeyboardInterrupt:
        pass
    finally:
        if started is not None:
            stop_server(started)
            print("stopped the Prefect server", flush=True)


if __name__ == "__main__":
    main()
