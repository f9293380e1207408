"""The flow end to end on tiny data, with Prefect's test server and a real MLflow store."""

import json
from pathlib import Path

from flows.tracking import Tracker
from otpipe.data.schema import read_dataset


def artifact_mtimes(home: Path) -> dict:
    return {p: p.stat().st_mtime_ns for p in (home / "artifacts").rglob("*") if p.is_file()}


def test_flow_labels_trains_evaluates_records_and_caches(prefect_harness, tiny_config, isolated_home):
    from flows.label_and_train import label_and_train

    config = str(tiny_config())
    out = label_and_train(config)
    results = {r["method"]: r for r in out["results"]}
    assert set(results) == {"iql+ot", "iql+true"}
    for r in results.values():
        assert len(r["scores"]) == 1
    assert results["iql+true"]["label_quality"]["step_correlation"] > 0.999
    ot_labelled = read_dataset(results["iql+ot"]["labelled_dataset"])
    assert ot_labelled.meta.labeller["method"] == "ot"
    assert "true_reward" in ot_labelled.table.column_names
    assert 0 < ot_labelled.column("reward").max() <= 5.0

    # MLflow: a parent run with the config, nested runs per method and per seed.
    runs = Tracker().find_runs("otpipe/tiny")
    by_name = {r.info.run_name: r for r in runs}
    parent = by_name[next(n for n in by_name if n.startswith("label-and-train"))]
    assert parent.data.params["steps"] == "30"
    assert by_name["iql+ot"].data.tags["mlflow.parentRunId"] == parent.info.run_id
    assert "label_step_correlation" in by_name["iql+ot"].data.metrics
    seed_run = by_name["iql+ot/seed0"]
    assert "normalized_score" in seed_run.data.metrics
    assert any(k.startswith("critic") or k.startswith("value") for k in seed_run.data.metrics)
    artifacts = {a.path for a in Tracker().client.list_artifacts(by_name["iql+ot"].info.run_id)}
    assert {"iql+ot-labels.png", "iql+ot-curves.png"} <= artifacts

    assert parent.data.tags["otpipe.version"] and seed_run.data.tags["otpipe.cached"] == "false"
    inputs = Tracker().client.get_run(seed_run.info.run_id).inputs.dataset_inputs
    assert [i.tags[0].value for i in inputs] == ["training"] and inputs[0].dataset.digest
    # The policy is an MLflow model that acts, loaded without otpipe's flow.
    import mlflow
    import numpy as np

    local = Tracker().client.download_artifacts(seed_run.info.run_id, "policy", str(isolated_home / "downloaded"))
    model = mlflow.pyfunc.load_model(local)
    actions = model.predict(np.zeros((4, 11), np.float32))
    assert actions.shape == (4, 3) and np.all(np.abs(actions) <= 1)
    assert list(model.metadata.signature.inputs.to_dict()[0]["tensor-spec"]["shape"]) == [-1, 11]
    # Artifacts live under $OTPIPE_HOME, not in the working directory.
    assert (
        Tracker()
        .client.get_experiment_by_name("otpipe/tiny")
        .artifact_location.startswith((isolated_home / "mlflow-artifacts").as_uri())
    )

    # A rerun with unchanged inputs redoes nothing but a deleted artifact, which is rebuilt
    # rather than trusted from the cache: no other artifact is rewritten.
    import shutil

    evaluations = isolated_home / "artifacts" / "evaluate_policy"
    shutil.rmtree(evaluations)
    before = artifact_mtimes(isolated_home)
    again = label_and_train(config)
    assert len(list(evaluations.glob("*/evaluation.json"))) == 2
    assert {p: t for p, t in artifact_mtimes(isolated_home).items() if evaluations not in p.parents} == before
    assert [r["scores"] for r in again["results"]] == [r["scores"] for r in out["results"]]
    # MLflow says the rerun's results were cached and links to the run that made them.
    seed_runs = [r for r in Tracker().find_runs("otpipe/tiny") if r.info.run_name == "iql+ot/seed0"]
    cached = [r for r in seed_runs if r.data.tags["otpipe.cached"] == "true"]
    assert len(seed_runs) == 2 and len(cached) == 1
    assert cached[0].data.tags["otpipe.first_recorded_run_id"] == seed_run.info.run_id
    assert "normalized_score" in cached[0].data.metrics

    # A change to the learner's config alone reuses the labels and retrains.
    label_dirs = set((isolated_home / "artifacts" / "merge_labels").iterdir())
    train_dirs = set((isolated_home / "artifacts" / "train_policy").iterdir())
    label_and_train(config, {"learners.iql.expectile": 0.8})
    assert set((isolated_home / "artifacts" / "merge_labels").iterdir()) == label_dirs
    assert len(set((isolated_home / "artifacts" / "train_policy").iterdir()) - train_dirs) == 2

    latest = isolated_home / "reports" / "tiny" / "latest"
    report = json.loads((latest / "results.json").read_text())
    assert {r["method"] for r in report["results"]} == {"iql+ot", "iql+true"}
    # The generated dataset's own score is the table's reference row.
    assert report["behaviour_score"] == out["behaviour_score"] and out["behaviour_score"] is not None
    assert "dataset (behaviour)" in (latest / "results.md").read_text()
    assert (report["steps"], report["seeds"], report["config"]["name"]) == (30, [0], "tiny")
    assert report["mlflow_run_id"] and report["date"] and report["otpipe"]
    # Each flow run kept its own report; `latest` is the newest.
    assert len([p for p in latest.parent.iterdir() if p.is_dir() and not p.is_symlink()]) == 3
    assert Path(out["report"]).is_file() and Path(out["report"]).parent != latest.resolve()
    parent_artifacts = {a.path for a in Tracker().client.list_artifacts(parent.info.run_id)}
    assert {"results.md", "results.json", "scores.png"} <= parent_artifacts
