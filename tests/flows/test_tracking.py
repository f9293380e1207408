import subprocess
from pathlib import Path

import pytest

from flows.tracking import Tracker, code_tags, flatten, tracking_uri

REPO = Path(__file__).resolve().parents[2]


def test_default_store_is_sqlite_under_the_workspace(isolated_home, monkeypatch):
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    assert tracking_uri() == f"sqlite:///{isolated_home / 'mlflow.db'}"


def test_nested_runs_params_and_batched_metrics(isolated_home, tmp_path):
    tracker = Tracker(f"sqlite:///{tmp_path / 'm.db'}")
    parent = tracker.start_run("otpipe/test", "parent", params={"a": {"b": 1, "c": [1, 2]}})
    child = tracker.start_run("otpipe/test", "child", parent_run_id=parent)
    tracker.log_history(child, [{"step": i, "loss": 1.0 / (i + 1)} for i in range(1500)])
    artifact = tmp_path / "note.txt"
    artifact.write_text("hi")
    tracker.log_artifact(child, artifact)
    tracker.end_run(child)
    tracker.end_run(parent)
    runs = {r.info.run_name: r for r in tracker.find_runs("otpipe/test")}
    assert runs["parent"].data.params == {"a.b": "1", "a.c": "[1, 2]"}
    assert runs["child"].data.tags["mlflow.parentRunId"] == parent
    history = tracker.client.get_metric_history(child, "loss")
    assert len(history) == 1500 and history[-1].step == 1499
    assert runs["child"].info.status == "FINISHED"
    # The artifacts of a local store live beside it, never in the working directory's ./mlruns.
    assert (tmp_path / "mlflow-artifacts" / "otpipe-test").is_dir()
    assert [a.path for a in tracker.client.list_artifacts(child)] == ["note.txt"]
    # So does MLflow's own "Default" experiment, made with the store.
    default = tracker.client.get_experiment_by_name("Default")
    assert default.artifact_location.startswith((tmp_path / "mlflow-artifacts").as_uri())


def test_flatten_truncates_long_values():
    assert flatten({"x": "y" * 600})["x"] == "y" * 500


def test_runs_record_the_checkouts_commit():
    # The grid's reports name the commit they ran at from this tag: a part run at
    # deaab94 said "commit not recorded" once tracking.py moved a folder up and asked git
    # about the checkout's parent.
    head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode != 0:
        pytest.skip("not a git checkout")
    assert code_tags()["mlflow.source.git.commit"].removesuffix("-dirty") == head.stdout.strip()
