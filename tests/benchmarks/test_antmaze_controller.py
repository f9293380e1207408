"""The AntMaze controller benchmark measures the snapshots it is given, and refuses one
trained elsewhere."""

import pytest

from benchmarks import antmaze_controller
from otpipe.antmaze.controller import ENV_ID
from tests.helpers import write_random_policy


def test_each_snapshot_named_gets_its_three_rates(tmp_path, capsys):
    paths = [write_random_policy(tmp_path, f"step_{s:09d}", seed=s, hidden=(8, 8), env=ENV_ID) for s in (1, 2)]
    antmaze_controller.main(["--episodes", "1", "--samples", "2", *map(str, ["--controller", *paths])])
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "antmaze-umaze: episodes reaching the evaluation goal within 700 steps, of 1"
    assert [line for line in out if not line.startswith("  ")][1:] == [str(p) for p in paths]
    assert [line.split()[0] for line in out[2:5]] == ["collector", "mean", "expected"]
    assert all(line.endswith("0.0%") for line in out if line.startswith("  "))  # a random ant reaches nothing


def test_a_snapshot_of_another_env_is_refused(tmp_path):
    hopper = write_random_policy(tmp_path, "hopper-medium")
    with pytest.raises(SystemExit, match="Hopper-v5.*not in 'AntGoalReaching-v0'"):
        antmaze_controller.main(["--controller", str(hopper)])
