"""`otpipe label`, `otpipe train`, `otpipe evaluate` on a tiny generated dataset."""

import json
import re

from typer.testing import CliRunner

from otpipe.cli import app
from otpipe.data.experts import top_k_episode_ids
from otpipe.data.schema import read_dataset

runner = CliRunner()


def test_label_train_evaluate(tmp_path):
    data, labelled, run = tmp_path / "data", tmp_path / "labelled", tmp_path / "run"
    assert (
        runner.invoke(app, ["data", "make", "hopper-random", "--out", str(data), "--transitions", "400"]).exit_code == 0
    )

    result = runner.invoke(
        app,
        [
            "label",
            str(data),
            "--out",
            str(labelled),
            "--method",
            "ot",
            "--experts",
            "2",
            "--param",
            "max_iterations=2000",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "correlation with the true rewards" in result.output
    ds = read_dataset(labelled)
    assert ds.meta.labeller["method"] == "ot" and ds.meta.labeller["experts"]["top_k"] == 2
    assert "step_correlation" in ds.meta.extra["label_quality"]
    assert (ds.column("reward") > 0).all() and (ds.column("reward") <= 5.0).all()

    result = runner.invoke(
        app,
        [
            "train",
            str(labelled),
            "--out",
            str(run),
            "--steps",
            "20",
            "--log-every",
            "10",
            "--param",
            "hidden=[32, 32]",
            "--param",
            "batch_size=16",
        ],
    )
    assert result.exit_code == 0, result.output
    assert (run / "policy.safetensors").exists()

    result = runner.invoke(app, ["evaluate", str(run), "--episodes", "2", "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["episodes"] == 2 and {"mean_return", "std_return", "normalized_score"} <= set(report)
    assert report["sampled"] is False
    result = runner.invoke(app, ["evaluate", str(run), "--episodes", "2", "--sample", "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["sampled"] is True


def test_label_errors(tmp_path):
    assert (
        runner.invoke(
            app, ["data", "make", "hopper-random", "--out", str(tmp_path / "d"), "--transitions", "100"]
        ).exit_code
        == 0
    )
    unknown = runner.invoke(app, ["label", str(tmp_path / "d"), "--out", str(tmp_path / "x"), "--method", "magic"])
    assert unknown.exit_code == 2 and "unknown labeller" in unknown.output
    bad_param = runner.invoke(
        app, ["label", str(tmp_path / "d"), "--out", str(tmp_path / "y"), "--param", "epsilom=0.1"]
    )
    assert bad_param.exit_code == 2 and "epsilom" in bad_param.output
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_label_and_train_on_the_command_line_take_the_datasets_familys_settings(tmp_path, make_dataset):
    maze = make_dataset(lengths=(6, 9, 4, 7, 5), obs_dim=29, act_dim=8, seed=1, env_id="AntMaze_UMaze-v5", name="maze")
    hopper = make_dataset(name="hop")
    tiny = ["--steps", "4", "--log-every", "2", "--param", "hidden=[8, 8]", "--param", "batch_size=4"]

    def train(dataset, out, *more):
        result = runner.invoke(app, ["train", str(dataset), "--out", str(tmp_path / out), *tiny, *more])
        assert result.exit_code == 0, result.output
        return json.loads((tmp_path / out / "run.json").read_text())["config"], result.output

    config, output = train(maze, "maze-true")
    assert (config["expectile"], config["temperature"], config["reward_scaling"]) == (0.9, 10.0, "antmaze")
    assert "antmaze settings for iql" in output
    config, _ = train(maze, "maze-said", "--param", "expectile=0.8")
    assert (config["expectile"], config["temperature"]) == (0.8, 10.0)  # what the user says wins
    config, output = train(hopper, "hopper")
    assert (config["expectile"], config["reward_scaling"]) == (0.7, "locomotion") and "settings for" not in output

    labelled = tmp_path / "maze-ot"
    result = runner.invoke(app, ["label", str(maze), "--out", str(labelled), "--param", "max_iterations=200"])
    assert result.exit_code == 0, result.output
    labeller = read_dataset(labelled).meta.labeller
    assert (labeller["params"]["beta"], labeller["params"]["divide_by_dim"]) == (1.0, False)
    assert labeller["experts"]["rank_by"] == "antmaze"
    config, _ = train(labelled, "maze-ot-run")  # OT labels on AntMaze: OTR's scaling and shift
    assert (config["reward_scaling"], config["reward_bias"]) == ("locomotion", -2.0)

    by_return, by_distance = (top_k_episode_ids(read_dataset(maze), 1, rank) for rank in ("return", "antmaze"))
    assert by_return != by_distance  # else the next check could not tell the rankings apart
    result = runner.invoke(app, ["data", "experts", str(maze), "--top-k", "1", "--out", str(tmp_path / "demo")])
    assert result.exit_code == 0, result.output
    assert read_dataset(tmp_path / "demo").meta.extra["expert_episode_ids"] == by_distance


def test_a_command_off_a_terminal_prints_its_progress_as_lines(tmp_path, make_dataset):
    # Rich draws no bar into a log file; the command must still say how far it is
    tiny = ["--steps", "4", "--log-every", "2", "--param", "hidden=[8, 8]", "--param", "batch_size=4"]
    hopper = make_dataset(obs_dim=11, act_dim=3)  # evaluable in Hopper-v5
    run = ["train", str(hopper), "--out", str(tmp_path / "run"), *tiny, "--eval-every", "2"]
    result = runner.invoke(app, run)
    assert result.exit_code == 0, result.output
    lines = [line for line in result.output.splitlines() if line.startswith("training iql: ")]
    assert lines[0].startswith("training iql: 2/4 updates") and lines[-1].startswith("training iql: 4/4 updates")
    assert re.search(r", last evaluation -?\d+\.\d$", lines[-1]), lines  # the score of its last evaluation


def test_train_refuses_unlabelled_data(tmp_path, make_dataset):
    path = make_dataset(rewards=False)
    result = runner.invoke(app, ["train", str(path), "--out", str(tmp_path / "run"), "--steps", "5"])
    assert result.exit_code == 2 and "unlabelled" in result.output


def test_otpipe_run_refuses_a_bad_param_in_one_line_before_any_work(tmp_path, isolated_home):
    from typer.testing import CliRunner

    from otpipe.cli import app

    result = CliRunner().invoke(app, ["run", "conf/quickstart.yaml", "--set", "labellers.ot.epsilon=abc"])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and "labellers.ot.epsilon" in lines[0] and "'abc'" in lines[0], result.output
    assert not (isolated_home / "artifacts").exists() and not (isolated_home / "prefect").exists()
    missing = CliRunner().invoke(app, ["run", str(tmp_path / "nope.yaml")])
    assert missing.exit_code == 2 and "nope.yaml: config file not found" in missing.output
