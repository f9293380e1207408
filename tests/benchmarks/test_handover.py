"""The handover benchmark: a starter acts an episode's first steps, the run's policy the rest."""

import re

import numpy as np
import pytest
from typer.testing import CliRunner

from benchmarks import handover
from otpipe.agents.train import load_policy
from otpipe.cli import app
from otpipe.evaluation import evaluate, rollout_returns

TINY = ["--steps", "6", "--log-every", "3", "--param", "hidden=[8, 8]", "--param", "batch_size=4"]


def test_the_starter_acts_exactly_the_first_steps_of_every_episode():
    calls = []

    def recorder(name, action):
        def act(obs):
            calls.append(name)
            return np.full(3, action, np.float32)

        return act

    returns, lengths = rollout_returns(
        "Hopper-v5", recorder("policy", 0.0), 2, starter=recorder("starter", 1.0), start_steps=4
    )
    assert len(calls) == sum(lengths)
    assert calls[:4] == ["starter"] * 4 and calls[4 : lengths[0]] == ["policy"] * (lengths[0] - 4)
    assert calls[lengths[0] : lengths[0] + 4] == ["starter"] * 4  # again from the next reset
    assert calls.count("starter") == 8


def test_it_prints_each_handovers_score_and_no_handover_is_the_runs_own_evaluation(tmp_path, make_dataset, capsys):
    dataset = make_dataset(lengths=(7, 9), obs_dim=11, act_dim=3)
    runs = []
    for seed in (0, 1):
        result = CliRunner().invoke(
            app, ["train", str(dataset), "--out", str(tmp_path / f"s{seed}"), "--seed", str(seed), *TINY]
        )
        assert result.exit_code == 0, result.output
        runs.append(tmp_path / f"s{seed}")
    handover.main([str(runs[0]), "--starter", str(runs[1]), "--steps", "0", "5", "--episodes", "2"])
    out = capsys.readouterr().out.splitlines()
    assert out[0].endswith("first N steps, 2 episodes each (Hopper-v5):")
    alone = evaluate("Hopper-v5", load_policy(runs[0]).mean_action, 2)
    lengths = ", ".join(str(n) for n in alone.lengths)
    assert out[1] == f"  N = 0: normalized score {alone.normalized_score:.1f}, episode lengths {lengths}"
    assert re.fullmatch(r"  N = 5: normalized score -?\d+\.\d, episode lengths \d+, \d+", out[2])


def test_a_starter_for_another_env_is_refused(tmp_path, make_dataset):
    runs = []
    for env_id, obs_dim, act_dim in (("Hopper-v5", 11, 3), ("Walker2d-v5", 17, 6)):
        dataset = make_dataset(lengths=(7, 9), obs_dim=obs_dim, act_dim=act_dim, name=env_id, env_id=env_id)
        result = CliRunner().invoke(app, ["train", str(dataset), "--out", str(tmp_path / env_id), *TINY])
        assert result.exit_code == 0, result.output
        runs.append(tmp_path / env_id)
    with pytest.raises(SystemExit, match="a policy for Walker2d-v5, not for Hopper-v5"):
        handover.main([str(runs[0]), "--starter", str(runs[1])])
