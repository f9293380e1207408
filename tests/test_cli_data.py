import json

from typer.testing import CliRunner

from otpipe.cli import app

runner = CliRunner()


def test_data_make_then_info_json(tmp_path):
    out = tmp_path / "d"
    made = runner.invoke(
        app, ["data", "make", "hopper-random", "--out", str(out), "--transitions", "300", "--seed", "2"]
    )
    assert made.exit_code == 0, made.output
    result = runner.invoke(app, ["data", "info", str(out), "--json"])
    assert result.exit_code == 0, result.output
    info = json.loads(result.stdout)
    assert info["transitions"] == 300 and info["obs_dim"] == 11 and info["act_dim"] == 3
    assert info["returns"]["min"] <= info["returns"]["mean"] <= info["returns"]["max"]
    assert info["episodes"] > 1  # a random hopper falls within a few dozen steps


def test_bad_input_exits_nonzero_naming_the_file(tmp_path):
    result = runner.invoke(app, ["data", "info", str(tmp_path)])
    assert result.exit_code == 2
    assert "dataset.json" in result.output and str(tmp_path.name) in result.output


def test_existing_output_is_not_overwritten(tmp_path):
    out = tmp_path / "d"
    assert (
        runner.invoke(app, ["data", "make", "hopper-random", "--out", str(out), "--transitions", "50"]).exit_code == 0
    )
    again = runner.invoke(app, ["data", "make", "hopper-random", "--out", str(out), "--transitions", "60"])
    assert again.exit_code == 2 and "already exists" in again.output
    info = json.loads(runner.invoke(app, ["data", "info", str(out), "--json"]).stdout)
    assert info["transitions"] == 50


def test_unknown_dataset_name(tmp_path):
    result = runner.invoke(app, ["data", "make", "ant-random", "--out", str(tmp_path / "x")])
    assert result.exit_code == 2 and "unknown dataset" in result.output


def test_medium_replay_without_shipped_snapshots_is_refused_naming_the_commands(tmp_path, monkeypatch):
    from otpipe import policies

    monkeypatch.setattr(policies, "POLICY_DIR", tmp_path)  # whatever this checkout ships
    import otpipe.policies.training_replay as training_replay

    monkeypatch.setattr(training_replay, "POLICY_DIR", tmp_path)
    result = runner.invoke(app, ["data", "make", "hopper-medium-replay", "--out", str(tmp_path / "x")])
    assert result.exit_code == 2 and "no medium-replay snapshots for hopper" in result.output
    assert "otpipe policy ship-replay" in " ".join(result.output.split())
    assert not (tmp_path / "x").exists()


def test_info_of_a_goal_reaching_dataset_says_how_often_its_collector_reached_the_goal(tmp_path):
    import numpy as np

    from otpipe.data.schema import DatasetMeta, make_table, write_dataset
    from tests.helpers import random_transitions

    cols = random_transitions((20, 1), 29, 8, 0, True)
    cols["reward"] = cols["terminal"].astype(np.float32)
    reaching = {
        "collector_episodes": 4,
        "reached_eval_goal": 0.5,
        "time_limit": 700,
        "reached_eval_goal_in_time": 0.25,
        "reached_own_goal": 0.75,
    }
    meta = DatasetMeta(
        "antmaze-umaze",
        "AntMaze_UMaze-v5",
        29,
        8,
        ref_min_score=0.0,
        ref_max_score=1.0,
        source={"goal_reaching": reaching},
    )
    path = write_dataset(tmp_path / "maze", make_table(**cols), meta).path
    result = runner.invoke(app, ["data", "info", str(path)], env={"COLUMNS": "240"})  # one line per row
    assert result.exit_code == 0, result.output
    assert (
        "50.0% of 4 collector episodes reach the evaluation goal (25.0% within the evaluation's 700 steps), "
        "75.0% their own" in " ".join(result.output.split())
    )
