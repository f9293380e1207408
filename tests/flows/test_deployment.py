"""The served deployment end to end: a real Prefect server, `python -m flows.serve`
(what `make serve` runs), and `prefect deployment run ... --watch` from the CLI.

Slow (a server start and a flow run on a busy machine take one to three minutes), so
the server is started once for the module and every process is killed by its
process group at teardown.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from flows import serve
from flows.tracking import PARENT_TAG, Tracker
from tests.helpers import REPO_ROOT, clean_env, free_port, get_json, start, stop, wait_for

pytestmark = pytest.mark.slow

SERVER_START_S = 240  # `prefect server start` takes 10-90 s on the busy 2-core machine
DEPLOYMENT_WAIT_S = 240
FLOW_RUN_S = 600


def test_ensure_server_reuses_a_server_that_answers(prefect_server, monkeypatch):
    def no_new_server(*args, **kwargs):
        raise AssertionError("ensure_server started a server although one answers")

    monkeypatch.setattr(serve.subprocess, "Popen", no_new_server)
    assert serve.server_answers(prefect_server)
    assert serve.ensure_server(prefect_server) is None
    assert not serve.server_answers(f"http://127.0.0.1:{free_port()}/api", timeout=0.5)


def test_relative_config_resolves_against_the_repo_root(tmp_path, monkeypatch):
    from otpipe.config import resolve_config

    monkeypatch.chdir(tmp_path)
    assert resolve_config("conf/quickstart.yaml") == REPO_ROOT / "conf" / "quickstart.yaml"
    (tmp_path / "conf").mkdir()
    (tmp_path / "conf" / "quickstart.yaml").write_text("name: local\n")
    assert resolve_config("conf/quickstart.yaml") == Path("conf/quickstart.yaml")  # the working directory's wins
    assert resolve_config("conf/missing.yaml") == Path("conf/missing.yaml")  # so the error names what was asked


def test_served_deployment_runs_from_the_cli_and_records_in_mlflow(
    prefect_server, tiny_config, isolated_home, tmp_path
):
    url = prefect_server
    # The serve process and its flow runs write to this test's workspace.
    env = clean_env(
        PREFECT_API_URL=url,
        OTPIPE_HOME=str(isolated_home),
        PREFECT_HOME=str(isolated_home / "prefect"),
        PREFECT_RUNNER_POLL_FREQUENCY="1",  # picks the run up within a second, not ten
        OTPIPE_RELABEL_CRON="0 0 1 1 *",  # the served relabel/scheduled must not fire during the test
    )
    serve_log = tmp_path / "serve.log"
    server = start([sys.executable, "-m", "flows.serve"], env, serve_log)
    try:
        deployment = wait_for(
            lambda: get_json(f"{url}/deployments/name/label-and-train/default"),
            DEPLOYMENT_WAIT_S,
            server,
            serve_log,
            "deployment label-and-train/default",
        )
        assert deployment["parameters"]["config"] == "conf/quickstart.yaml"

        config = tiny_config()
        cli_env = clean_env(PREFECT_API_URL=url, PREFECT_HOME=str(tmp_path / "cli-prefect-home"))
        run = subprocess.run(
            [
                sys.executable,
                "-m",
                "prefect",
                "deployment",
                "run",
                "label-and-train/default",
                "--param",
                f"config={config}",
                "--watch",
                "--watch-timeout",
                str(FLOW_RUN_S),
            ],
            cwd=REPO_ROOT,
            env=cli_env,
            capture_output=True,
            text=True,
            timeout=FLOW_RUN_S + 120,
        )
        output = run.stdout + run.stderr
        assert run.returncode == 0, f"{output[-4000:]}\n--- serve log ---\n{serve_log.read_text()[-4000:]}"
        assert "Completed" in output
        flow_run_id = re.search(r"UUID: ([0-9a-f-]{36})", output).group(1)
        flow_run = get_json(f"{url}/flow_runs/{flow_run_id}")
        assert flow_run["state"]["type"] == "COMPLETED"
        assert flow_run["parameters"]["config"] == str(config)
    finally:
        stop(server)

    # MLflow, in the store under this OTPIPE_HOME: the flow run's parent run and its
    # nested runs per method and per seed.
    runs = Tracker().find_runs("otpipe/tiny")
    parents = [r for r in runs if r.data.tags.get("prefect.flow_run_id") == flow_run_id]
    assert len(parents) == 1, [r.data.tags for r in runs]
    parent = parents[0]
    assert parent.info.status == "FINISHED"
    assert parent.data.tags["prefect.deployment"] == "default"
    assert parent.data.tags["config_file"] == str(config)
    assert parent.data.params["steps"] == "30"
    methods = {r.info.run_name: r for r in runs if r.data.tags.get(PARENT_TAG) == parent.info.run_id}
    assert set(methods) == {"iql+ot", "iql+true"}
    for name, method in methods.items():
        seeds = [r for r in runs if r.data.tags.get(PARENT_TAG) == method.info.run_id]
        assert [r.info.run_name for r in seeds] == [f"{name}/seed0"]
        assert "normalized_score" in seeds[0].data.metrics
    # The flow's tasks wrote their artifacts, each with Prefect's cache record, into the workspace.
    assert list((isolated_home / "artifacts" / "train_policy").glob("*/seed0/run.json"))
    assert list((isolated_home / "artifacts" / "train_policy").glob("*/.prefect-result"))


def prefect_cli(args: list[str], env: dict, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "prefect", *args],
        cwd=REPO_ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_prefect_deploy_and_a_process_worker_run_a_deployment(prefect_server, tiny_config, isolated_home, tmp_path):
    """What a user of prefect.yaml does: a work pool, `prefect deploy`, a worker, a run."""
    url = prefect_server
    cli_env = clean_env(PREFECT_API_URL=url, PREFECT_HOME=str(tmp_path / "cli-prefect-home"))
    pool = prefect_cli(["work-pool", "create", "otpipe-process", "--type", "process"], cli_env)
    assert pool.returncode == 0 or "already exists" in pool.stdout + pool.stderr, pool.stdout + pool.stderr
    deploy = prefect_cli(["--no-prompt", "deploy", "--name", "default"], {**cli_env, "OTPIPE_REPO": str(REPO_ROOT)})
    assert deploy.returncode == 0, (deploy.stdout + deploy.stderr)[-4000:]
    deployment = get_json(f"{url}/deployments/name/label-and-train/default")
    assert deployment["pull_steps"][0]["prefect.deployments.steps.set_working_directory"]["directory"] == str(REPO_ROOT)

    worker_env = clean_env(
        PREFECT_API_URL=url,
        OTPIPE_HOME=str(isolated_home),
        PREFECT_HOME=str(isolated_home / "prefect"),
        PREFECT_WORKER_QUERY_SECONDS="1",  # picks the run up within a second, not ten
    )
    worker_log = tmp_path / "worker.log"
    worker = start(
        [sys.executable, "-m", "prefect", "worker", "start", "--pool", "otpipe-process"], worker_env, worker_log
    )
    try:
        run = prefect_cli(
            [
                "deployment",
                "run",
                "label-and-train/default",
                "--param",
                f"config={tiny_config()}",
                "--watch",
                "--watch-timeout",
                str(FLOW_RUN_S),
            ],
            cli_env,
            timeout=FLOW_RUN_S + 120,
        )
        output = run.stdout + run.stderr
        assert run.returncode == 0 and "Completed" in output, (
            f"{output[-3000:]}\n--- worker log ---\n{worker_log.read_text()[-4000:]}"
        )
    finally:
        stop(worker)
    assert [
        r.info.status for r in Tracker().find_runs("otpipe/tiny") if r.info.run_name.startswith("label-and-train")
    ] == ["FINISHED"]
