"""The shipped behaviour policies: loadable, within their targets, reproducible."""

import json
import os
import platform
import subprocess
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from otpipe import policies
from otpipe.agents.behaviour import TARGETS
from otpipe.cli import app
from otpipe.evaluation import evaluate

SHIPPED = policies.available()


def test_the_policies_folder_ships_something():
    assert SHIPPED, "no behaviour policy shipped"


@pytest.mark.parametrize("name", SHIPPED)
def test_record_meets_target_and_replays(name):
    record = policies.training_record(name)
    family, level = name.split("-")
    lo, hi = TARGETS[level]
    evaluation = record["evaluation"]
    assert evaluation["episodes"] == 20
    assert lo <= evaluation["normalized_score"] <= hi
    assert record["command"].startswith("otpipe policy train")
    policy = policies.load(name)
    assert policy.metadata["env_id"] == record["env_id"]
    # The first two evaluation episodes replay exactly, in any process on any CPU (see the test
    # below): the record is this file's.
    replay = evaluate(record["env_id"], policy.mean_action, 2, seed=evaluation["seed"])
    np.testing.assert_allclose(replay.returns, evaluation["returns"][:2], rtol=1e-6)


def test_policy_evaluate_json(tmp_path):
    name = SHIPPED[0]
    result = CliRunner().invoke(app, ["policy", "evaluate", name, "--episodes", "1", "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert {"mean_return", "normalized_score"} <= set(report)


def test_unknown_policy_exits_2():
    result = CliRunner().invoke(app, ["policy", "evaluate", "hopper-legendary"])
    assert result.exit_code == 2 and "no behaviour policy" in result.output


def test_policy_list_shows_every_shipped_policy():
    result = CliRunner().invoke(app, ["policy", "list"], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    for name in SHIPPED:
        assert name in result.output


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="OpenBLAS's x86 kernel names")
def test_actions_are_the_same_bits_whichever_blas_kernel_computes_them():
    """OpenBLAS picks its matmul kernel by CPU (and a fresh-clone test run got another one
    than a script on the same machine): float32 sums in another order moved a shipped
    walker2d policy's rollout from a return of 3364 to 1081. The policy's actions must not
    depend on it (`NumpyPolicy.mean_and_log_std`)."""
    script = (
        "import hashlib, numpy as np; from otpipe import policies; "
        "pol = policies.load('walker2d-medium'); "
        "obs = np.random.default_rng(1).normal(size=(300, 17)).astype(np.float32); "
        "print(hashlib.sha256(b''.join(pol.mean_action(o).tobytes() for o in obs)).hexdigest())"
    )
    digests = {
        core: subprocess.run(
            [sys.executable, "-c", script],
            env={**os.environ, "OPENBLAS_CORETYPE": core},
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        for core in ("Prescott", "Haswell")  # SSE3 and AVX2 kernels: both run on any x86-64 CPU of today
    }
    assert len(set(digests.values())) == 1, digests
