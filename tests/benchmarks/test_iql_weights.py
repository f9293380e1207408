"""The IQL weights benchmark reads a trained run's own critic at its last checkpoint."""

import re

import numpy as np
import pytest
from safetensors.numpy import load_file
from typer.testing import CliRunner

from benchmarks import iql_weights
from otpipe.agents.loop import latest_checkpoint, load_state
from otpipe.agents.registry import make_learner
from otpipe.cli import app
from otpipe.data.schema import read_dataset

TINY = ["--steps", "6", "--log-every", "3", "--param", "hidden=[8, 8]", "--param", "batch_size=4"]


def train(dataset, out, *more):
    result = CliRunner().invoke(app, ["train", str(dataset), "--out", str(out), *TINY, *more])
    assert result.exit_code == 0, result.output
    return out


def test_a_runs_checkpoint_gives_back_the_state_it_trained(tmp_path, make_dataset):
    dataset = make_dataset(lengths=(7, 9))
    run = train(dataset, tmp_path / "run", "--seed", "3")
    learner = make_learner("iql", 6, {"hidden": [8, 8], "batch_size": 4})
    data = learner.prepare_data(read_dataset(dataset), None)
    state = load_state(learner, data, 3, latest_checkpoint(run / "checkpoints"))
    policy = load_file(run / "policy.safetensors")
    kernel = np.asarray(state.actor["MLP_0"]["Dense_0"]["kernel"])
    np.testing.assert_array_equal(kernel, policy["MLP_0/Dense_0/kernel"])


def test_the_spread_is_printed_per_temperature_and_a_run_of_another_learner_refused(tmp_path, make_dataset, capsys):
    dataset = make_dataset(lengths=(7, 9))
    iql_weights.main([str(train(dataset, tmp_path / "iql")), "--temperatures", "0", "10", "--rows", "12"])
    out = capsys.readouterr().out.splitlines()
    assert out[0].endswith("advantage weights over 12 rows (clip 100)")
    assert out[1].startswith("  temperature 0: effective sample 1.000 of the rows, 0.000 at the clip")
    assert re.fullmatch(r"  temperature 10: effective sample 0\.\d{3} of the rows, .*", out[2])
    assert out[3].startswith("  advantage quantiles 5/25/50/75/95 %:")
    with pytest.raises(SystemExit, match="'td3bc' run, not IQL's"):
        iql_weights.main([str(train(dataset, tmp_path / "td3bc", "--algo", "td3bc"))])
