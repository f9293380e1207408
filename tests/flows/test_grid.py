"""The benchmark grid end to end: 2 datasets x 2 methods x 2 seeds, a few dozen updates."""

import json
import textwrap
from pathlib import Path

import pytest

from flows.tracking import Tracker

GRID = """
name: tiny-grid
budget: "tiny: 40 updates, 2 seeds"
datasets:
  # random data, set against the published medium rows only to exercise the layout
  - {name: hopper-random, make: hopper-random, transitions: 800, published_as: hopper-medium-v2}
  - {name: walker2d-random, make: walker2d-random, transitions: 800, overrides: {steps: 20}}
pipeline:
  experts: {top_k: 1}
  methods:
    - {labeller: "true", learner: iql}
    - {labeller: ot, learner: iql}
  labellers: {ot: {epsilon: 0.05, threshold: 1.0e-3}}
  learners: {iql: {hidden: [16, 16], batch_size: 16}}
  steps: 40
  seeds: [0, 1]
  episodes_per_shard: 40
  evaluation: {episodes: 1, every: 20, episodes_during: 1}
tables: [report-table1]
runner: {workers: 2}
"""


@pytest.fixture
def grid_config(tmp_path):
    path = tmp_path / "grid.yaml"
    path.write_text(textwrap.dedent(GRID))
    return path


def test_grid_config_expands_into_one_pipeline_per_dataset(grid_config):
    from otpipe.config import load_grid

    grid = load_grid(grid_config)
    (hopper, hopper_cfg), (walker, walker_cfg) = grid.cells()
    assert (hopper.published_name(), walker.published_name()) == ("hopper-medium-v2", "walker2d-random-v2")
    assert (hopper_cfg.steps, walker_cfg.steps) == (40, 20)  # a dataset's own overrides
    assert [m.name for m in hopper_cfg.resolved()] == ["iql+true", "iql+ot"]
    assert hopper_cfg.dataset.make == "hopper-random" and hopper_cfg.runner.workers == 2
    assert load_grid(grid_config, {"include_optional": True}).cells()[0][1].methods == hopper_cfg.methods  # none listed
    with pytest.raises(
        ValueError, match=r"datasets\[0\] \(hopper-random\): methods\[1\] \(iql\+ot\): labellers.ot.alpha"
    ):
        load_grid(grid_config, {"pipeline.labellers.ot.alpha": "big"})
    with pytest.raises(ValueError, match="tables: 'table-9'"):
        load_grid(grid_config, {"tables": ["table-9"]})
    # a part of the grid: its datasets with the config's own overrides, an unknown name refused
    ((part, part_cfg),) = load_grid(grid_config, {"only": ["walker2d-random"]}).cells()
    assert part.name == "walker2d-random" and part_cfg.steps == 20
    with pytest.raises(ValueError, match=r"only: 'walker2d-medium' is not one of the grid's datasets"):
        load_grid(grid_config, {"only": ["walker2d-medium"]})


def test_grid_runs_every_cell_reports_and_resumes_from_its_cache(prefect_harness, grid_config, isolated_home):
    from flows.grid import benchmark_grid

    out = benchmark_grid(str(grid_config))
    cells = {c["dataset"]: c for c in out["results"]["cells"]}
    assert set(cells) == {"hopper-random", "walker2d-random"}
    for cell in cells.values():
        assert set(cell["methods"]) == {"iql+true", "iql+ot"}
        for result in cell["methods"].values():
            assert result["error"] is None and len(result["scores"]) == 2
            assert set(result["curves"]) == {"seed0", "seed1"}  # evaluations during training
            # the final evaluation's episodes, each seed's
            assert set(result["episode_lengths"]) == {"seed0", "seed1"}
            assert all(len(n) == 1 and 1 <= n[0] <= 1000 for n in result["episode_lengths"].values())  # 1 episode
    assert [p[0] for p in cells["walker2d-random"]["methods"]["iql+ot"]["curves"]["seed0"]] == [20]
    assert [p[0] for p in cells["hopper-random"]["methods"]["iql+ot"]["curves"]["seed0"]] == [20, 40]

    assert out["results"]["cpu_s"] > 0  # the local runner trains in this process: its work is counted
    report = Path(out["report"])
    text = report.read_text()
    assert "(CPU " in text
    assert "Table 1, locomotion" in text and "iql+ot (published)" in text and "tiny: 40 updates" in text
    table1 = text.split("#### Table 1")[1].split("####")[0].splitlines()
    [hopper_row] = [line for line in table1 if line.startswith("| hopper-random |")]
    assert (
        "± " in hopper_row and "(2)" in hopper_row and "72.2" in hopper_row and "65.9" in hopper_row
    )  # beside the published
    assert not any(line.startswith("| walker2d-random |") for line in table1)  # no published row
    convergence = text.split("#### Does iql+true reach")[1].split("####")[0]
    assert "| hopper-random |" in convergence and "| walker2d-random |" in convergence
    assert {p.name for p in report.parent.iterdir()} >= {"report.md", "results.json", "scores.png", "curves.png"}
    assert (report.parent.parent / "latest").resolve() == report.parent.resolve()

    runs = {r.info.run_name: r for r in Tracker().find_runs("otpipe/tiny-grid")}
    assert {"hopper-random", "walker2d-random", "hopper-random/iql+ot", "hopper-random/iql+ot/seed1"} <= set(runs)
    assert runs["hopper-random/iql+ot"].data.tags["mlflow.parentRunId"] == runs["hopper-random"].info.run_id

    # Run again: every step is a cache hit, the numbers are the same, and the first report survives.
    trained = {
        p: p.stat().st_mtime_ns for p in (isolated_home / "artifacts" / "train_policy").rglob("policy.safetensors")
    }
    again = benchmark_grid(str(grid_config))
    assert {
        p: p.stat().st_mtime_ns for p in (isolated_home / "artifacts" / "train_policy").rglob("policy.safetensors")
    } == trained
    assert [c["methods"]["iql+ot"]["scores"] for c in again["results"]["cells"]] == [
        c["methods"]["iql+ot"]["scores"] for c in out["results"]["cells"]
    ]
    assert report.is_file() and Path(again["report"]) != report
    # Its wall time is the rerun's own, and its report says the trainings came from the cache.
    assert {r["cached"] for c in out["results"]["cells"] for r in c["methods"].values()} == {False}
    assert {r["cached"] for c in again["results"]["cells"] for r in c["methods"].values()} == {True}
    assert "(4 of 4 trainings found in the cache)" in Path(again["report"]).read_text()
    assert "found in the cache" not in text
    assert json.loads(Path(again["report"]).with_name("results.json").read_text())["grid"] == "tiny-grid"


def test_a_dataset_that_cannot_be_read_costs_its_own_row_only(prefect_harness, grid_config, tmp_path, isolated_home):
    from flows.grid import benchmark_grid

    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "dataset.json").write_text('{"name": "half a file"')  # truncated
    datasets = [
        {"name": "hopper-random", "make": "hopper-random", "transitions": 800},
        {"name": "mine", "path": str(broken)},
    ]
    overrides = {"datasets": datasets, "pipeline.methods": [{"labeller": "true"}], "pipeline.seeds": [0]}
    out = benchmark_grid(str(grid_config), overrides)
    results = out["results"]
    assert [c["dataset"] for c in results["cells"]] == ["hopper-random"]
    assert len(results["cells"][0]["methods"]["iql+true"]["scores"]) == 1
    [failed] = results["failed_datasets"]
    assert failed["dataset"] == "mine" and "dataset.json" in failed["error"]
    text = Path(out["report"]).read_text()
    assert "Datasets that failed before training" in text and "- mine: " in text
