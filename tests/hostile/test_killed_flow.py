"""Class 8, an interrupted flow: its training, its temporary Prefect server, its MLflow run.

A flow sent SIGTERM stops its training at a checkpoint, its server and its run in
seconds.  One SIGKILLed mid-run cannot stop the temporary server it started nor end
its MLflow run; the next flow stops the orphan and marks the run KILLED."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import psutil
import pytest

from flows.leftovers import EPHEMERAL_APP, clean_leftovers, orphaned_servers
from flows.tracking import Tracker

pytestmark = pytest.mark.slow
REPO_ROOT = Path(__file__).resolve().parents[2]

LONG = """
name: killed
dataset: {make: hopper-random, transitions: 600, seed: 0}
methods: [{labeller: none, learner: bc}]   # BC: the smallest update to compile, no labels to make
learners: {bc: {hidden: [16, 16], batch_size: 16}}
steps: 100000000
episodes_per_shard: 50
evaluation: {episodes: 1}
"""


def servers_of(home: Path) -> list[psutil.Process]:
    found = []
    for process in psutil.process_iter(["cmdline"]):
        try:
            if EPHEMERAL_APP in (process.info["cmdline"] or []) and process.environ().get("PREFECT_HOME") == str(home):
                found.append(process)
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            pass
    return found


def wait(condition, timeout: float, what: str, log: Path):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(1)
    pytest.fail(f"{what} not within {timeout:.0f} s\n{log.read_text()[-3000:]}")


def start_long_flow(tmp_path: Path, home: Path) -> tuple[subprocess.Popen, Path, Path]:
    """`otpipe run` of a training that never ends by itself: (its process, its log, its Prefect home)."""
    config = tmp_path / "long.yaml"
    config.write_text(textwrap.dedent(LONG))
    prefect_home = home / "prefect"
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PREFECT_", "MLFLOW_"))}
    env.update(OTPIPE_HOME=str(home), PREFECT_HOME=str(prefect_home), PREFECT_SERVER_ANALYTICS_ENABLED="false")
    log = tmp_path / "flow.log"
    flow = subprocess.Popen(
        [sys.executable, "-m", "otpipe.cli", "run", str(config)],
        cwd=REPO_ROOT,
        env=env,
        stdout=open(log, "wb"),
        stderr=subprocess.STDOUT,
    )
    return flow, log, prefect_home


def test_sigterm_stops_a_training_flow_at_a_checkpoint_and_ends_its_server_and_run(tmp_path, isolated_home):
    # Prefect's flow waits for its task threads: before otpipe.stopping, a SIGTERM (or
    # Ctrl-C) left the process training until the training's end.
    flow, log, prefect_home = start_long_flow(tmp_path, isolated_home)
    try:
        wait(lambda: "/100,000,000 updates" in log.read_text(errors="replace"), 240, "the training's progress", log)
        flow.send_signal(signal.SIGTERM)
        assert flow.wait(timeout=60) == 128 + signal.SIGTERM, log.read_text()[-3000:]
        assert "checkpoints saved, the same call continues from them" in log.read_text()
        assert list(isolated_home.glob("artifacts/train_policy/*/seed0/checkpoints/step_*.safetensors"))
        assert not servers_of(prefect_home)
        assert {r.info.status for r in Tracker().find_runs("otpipe/killed")} == {"FAILED"}
    finally:
        flow.kill()
        for server in servers_of(prefect_home):
            server.kill()


def test_the_next_flow_stops_a_killed_flows_server_and_ends_its_mlflow_run(tmp_path, isolated_home, monkeypatch):
    flow, log, prefect_home = start_long_flow(tmp_path, isolated_home)
    try:
        wait(lambda: servers_of(prefect_home), 240, "the flow's temporary server", log)
        wait(
            lambda: [r for r in Tracker().find_runs("otpipe/killed") if r.info.status == "RUNNING"],
            240,
            "the flow's MLflow run",
            log,
        )
        assert orphaned_servers(str(prefect_home)) == []  # its flow is alive: not an orphan
        flow.send_signal(signal.SIGKILL)
        flow.wait(timeout=30)
        wait(lambda: orphaned_servers(str(prefect_home)), 30, "the orphaned server", log)

        monkeypatch.setenv("PREFECT_HOME", str(prefect_home))
        clean_leftovers(Tracker())
        assert wait(lambda: not servers_of(prefect_home), 30, "the server's end", log)
        runs = Tracker().find_runs("otpipe/killed")
        assert runs and {r.info.status for r in runs} == {"KILLED"}
    finally:
        flow.kill()
        for server in servers_of(prefect_home):
            server.kill()
