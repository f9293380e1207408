"""The label benchmark's accounting on tiny clouds (the full run generates MuJoCo data)."""

import json
import os
import subprocess
import sys

import numpy as np

from otpipe.bench_label import _run_group, format_label_bench


def walks(lengths, seed, dim=5):
    rng = np.random.default_rng(seed)
    return [np.cumsum(rng.normal(size=(n, dim)), axis=0).astype(np.float32) for n in lengths]


def test_group_times_both_and_scores_against_float64():
    episodes, experts = walks([40, 40, 25], seed=0), walks([50], seed=1)
    group = _run_group(episodes, experts, thresholds=(1e-4, 1e-6), repeats=1, exact_for=2,
                       reference_iterations=100, dim=5, check_every=None)  # fmt: skip
    assert group["episodes"] == 3 and group["lengths"] == [25, 40] and group["scored_episodes"] == 2
    assert group["reference_ms"] > 0 and group["exact_all_converged"]
    loose, tight = group["otpipe"]["0.0001"], group["otpipe"]["1e-06"]
    assert loose["all_converged"] and tight["all_converged"]
    assert loose["ratio"] == group["reference_ms"] / loose["ms"]
    # Tighter thresholds cost iterations and buy accuracy; both within the 1e-3 target.
    assert tight["iterations_mean"] >= loose["iterations_mean"]
    assert tight["max_error"] <= loose["max_error"] < 1e-3
    result = {"epsilon": 0.01, "reference": "ref", "otpipe": {"solver": "AndersonSinkhorn", "check_every": None},
              "groups": {"tiny": group}, "peak_rss_mb": 1.0, "load_average": {"before": 0.1, "after": 0.2},
              "cpu_count": 2, "backend": "cpu", "devices": 1, "data_s": 0.0, "wall_s": 1.0}  # fmt: skip
    table = format_label_bench(result)
    assert "tiny" in table and "1e-06" in table and json.loads(json.dumps(result)) == result


def test_cpu_cores_become_devices_unless_set_or_too_late():
    script = "from otpipe.devices import use_cpu_cores_as_devices as f; a = f(); import jax; print(a, jax.device_count(), f())"
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["JAX_PLATFORMS"] = "cpu"
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True).stdout.split()
    cores = len(os.sched_getaffinity(0))
    assert out == (["True", str(cores), "False"] if cores > 1 else ["False", "1", "False"])
    env["XLA_FLAGS"] = "--xla_force_host_platform_device_count=3"  # the user's setting wins
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "3", "False"]
