"""relabel/on-new-logs end to end: a real Prefect server, `python -m flows.serve`, and
`otpipe logs push`, whose event runs the deployment through its trigger.

First push: two log files -> version 1 (the pipeline's labelled dataset) and
version 2 (plus the files' episodes).  Second push: one of them again, a broken file
and a new one -> version 3 adds only the new one, the broken one is quarantined.
"""

from __future__ import annotations

import json
import subprocess
import sys
import urllib.request

import numpy as np
import pyarrow.parquet as pq
import pytest

from flows.tracking import Tracker
from otpipe.data.schema import read_dataset
from tests.helpers import clean_env, get_json, start, stop, wait_for, write_log

pytestmark = pytest.mark.slow

DEPLOYMENT_WAIT_S = 240
RUN_WAIT_S = 240
CONFIG = """
name: inbox-e2e
dataset: {{path: {dataset}}}
experts: {{top_k: 1}}
methods:
  - {{labeller: "true", learner: iql}}
episodes_per_shard: 2
relabel: {{settle_s: 0}}
"""


def post_json(url: str, body: dict):
    request = urllib.request.Request(
        url, data=json.dumps(body).encode(), headers={"Content-Type": "application/json"}, method="POST"
    )
    try:
        with urllib.request.urlopen(request, timeout=5) as response:
            return json.loads(response.read())
    except (OSError, ValueError):
        return None


def finished_runs(url: str, deployment_id: str) -> list[dict]:
    runs = post_json(f"{url}/flow_runs/filter", {"flow_runs": {"deployment_id": {"any_": [deployment_id]}}}) or []
    return [r for r in runs if r["state"]["type"] in ("COMPLETED", "FAILED", "CRASHED", "CANCELLED")]


def set_nan(cols):
    cols["observation"][2, 1] = np.nan


def test_pushed_logs_trigger_relabel_and_append_exactly_once(prefect_server, make_dataset, isolated_home, tmp_path):
    url = prefect_server
    config = tmp_path / "inbox-e2e.yaml"
    config.write_text(CONFIG.format(dataset=make_dataset(lengths=(5, 8, 3, 6))))
    logs = tmp_path / "logs"
    write_log(logs / "day1-a.parquet", [4, 3], first_id=0, seed=1)  # ids that clash with the dataset's
    write_log(logs / "day1-b.parquet", [5], first_id=50, seed=2)
    write_log(logs / "day2-bad.parquet", [3], first_id=60, seed=3, corrupt=set_nan)
    write_log(logs / "day2-c.parquet", [2, 2], first_id=70, seed=4)

    env = clean_env(
        PREFECT_API_URL=url,
        OTPIPE_HOME=str(isolated_home),
        PREFECT_HOME=str(isolated_home / "prefect"),
        PREFECT_RUNNER_POLL_FREQUENCY="1",
        OTPIPE_RELABEL_CRON="0 0 1 1 *",  # no scheduled run during the test
    )
    isolated_home.mkdir(parents=True, exist_ok=True)
    serve_log = tmp_path / "serve.log"
    server = start([sys.executable, "-m", "flows.serve"], env, serve_log)
    try:
        deployment = wait_for(
            lambda: get_json(f"{url}/deployments/name/relabel/on-new-logs"),
            DEPLOYMENT_WAIT_S,
            server,
            serve_log,
            "deployment relabel/on-new-logs",
        )
        scheduled = wait_for(
            lambda: get_json(f"{url}/deployments/name/relabel/scheduled"),
            DEPLOYMENT_WAIT_S,
            server,
            serve_log,
            "deployment relabel/scheduled",
        )
        assert scheduled["schedules"][0]["schedule"]["cron"] == "0 0 1 1 *"
        runs_it = lambda a: any(action.get("deployment_id") == deployment["id"] for action in a["actions"])  # noqa: E731
        wait_for(
            lambda: [a for a in post_json(f"{url}/automations/filter", {}) or [] if runs_it(a)],
            DEPLOYMENT_WAIT_S,
            server,
            serve_log,
            "the deployment's trigger",
        )

        def push(*names: str) -> None:
            done = len(finished_runs(url, deployment["id"]))
            result = subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "otpipe.cli",
                    "logs",
                    "push",
                    *(str(logs / n) for n in names),
                    "--config",
                    str(config),
                ],
                cwd=tmp_path,
                env=env,
                capture_output=True,
                text=True,
                timeout=120,
            )
            assert result.returncode == 0 and "announced otpipe.logs.arrived" in result.stderr, (
                result.stdout + result.stderr
            )
            runs = wait_for(
                lambda: len(finished_runs(url, deployment["id"])) > done and finished_runs(url, deployment["id"]),
                RUN_WAIT_S,
                server,
                serve_log,
                f"the relabel run for {names}",
            )
            latest = max(runs, key=lambda r: r["expected_start_time"])
            assert latest["state"]["type"] == "COMPLETED", serve_log.read_text()[-6000:]
            assert latest["parameters"]["config"] == str(config)  # from the event, through the trigger

        store = isolated_home / "labelled" / "inbox-e2e" / "true"
        push("day1-a.parquet", "day1-b.parquet")
        v1, v2 = read_dataset(store / "v0001"), read_dataset(store / "v0002")
        assert v1.meta.episodes == 4 and v2.meta.episodes == 4 + 3
        assert (
            v2.table.slice(0, v1.table.num_rows).select(v1.table.column_names).equals(v1.table)
        )  # the old episodes, as they were
        new_rows = v2.table.slice(v1.table.num_rows)
        files = {n: pq.read_table(logs / n) for n in ("day1-a.parquet", "day1-b.parquet", "day2-c.parquet")}
        np.testing.assert_array_equal(
            new_rows.column("reward").to_numpy(),
            np.concatenate([files[n].column("reward").to_numpy() for n in ("day1-a.parquet", "day1-b.parquet")]),
        )
        assert np.unique(v2.column("episode_id")).tolist() == list(range(7))  # unique: the logs' ids were renumbered
        assert [r["file"] for r in v2.meta.extra["ingested"]] == ["day1-a.parquet", "day1-b.parquet"]

        push("day1-a.parquet", "day2-bad.parquet", "day2-c.parquet")
        v3 = read_dataset(store / "v0003")
        assert sorted(p.name for p in store.iterdir() if p.name.startswith("v")) == ["v0001", "v0002", "v0003"]
        assert v3.meta.episodes == 7 + 2  # day1-a again added nothing
        assert v3.table.slice(0, v2.table.num_rows).select(v2.table.column_names).equals(v2.table)
        np.testing.assert_array_equal(
            v3.table.slice(v2.table.num_rows).column("reward").to_numpy(),
            files["day2-c.parquet"].column("reward").to_numpy(),
        )
        assert [r["file"] for r in v3.meta.extra["ingested"]] == ["day1-a.parquet", "day1-b.parquet", "day2-c.parquet"]
        inbox = isolated_home / "inbox" / "inbox-e2e"
        reason = json.loads((inbox / "_quarantine" / "day2-bad.parquet.reason.json").read_text())
        assert "NaN" in reason["reason"]
        assert not list(inbox.glob("*.parquet"))  # nothing left waiting
    finally:
        stop(server)

    # MLflow: one run per relabel run, with what it took and added.
    runs = sorted(Tracker().find_runs("otpipe/inbox-e2e"), key=lambda r: r.info.start_time)
    assert [r.info.status for r in runs] == ["FINISHED", "FINISHED"]
    first, second = (r.data for r in runs)
    assert (first.metrics["files_taken"], first.metrics["episodes_added"], first.metrics["version"]) == (2, 3, 2)
    assert (second.metrics["files_taken"], second.metrics["files_duplicate"], second.metrics["files_quarantined"]) == (
        1,
        1,
        1,
    )
    assert (second.metrics["episodes_added"], second.metrics["version"], second.metrics["dataset_episodes"]) == (
        2,
        3,
        9,
    )
    assert (
        second.tags["prefect.deployment"] == "on-new-logs"
        and second.tags["relabel.files_quarantined"] == "day2-bad.parquet"
    )
    assert "label_mean" in second.metrics
    artifacts = {a.path for a in Tracker().client.list_artifacts(runs[1].info.run_id)}
    assert {"relabel.json", "v0003"} <= artifacts
