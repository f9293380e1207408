"""The training benchmark's table, on tiny learners (its numbers are timings: only their
consistency is tested, never their size)."""

from __future__ import annotations

import pytest

from benchmarks import train as bench

# One learner: the benchmark's code is the same for every learner but DemoDICE's data
# (a second learner here cost 15-17 s of compiling for nothing more tested).
TINY = {"iql": dict(hidden=(16,), batch_size=8)}


@pytest.fixture(scope="module")
def results() -> dict[str, dict]:
    return {
        algo: bench.stack_rates(algo, seconds=0.02, repeats=1, widths=(1, 2), config=config, rows=200)
        for algo, config in TINY.items()
    }


@pytest.mark.parametrize("algo", sorted(TINY))
def test_stack_rates_compare_every_width_with_one_seed_at_a_time(results, algo):
    result = results[algo]
    assert result["algo"] == algo and list(result["stacked"]) == [2] and result["batch_size"] == 8
    two = result["stacked"][2]
    assert result["alone_updates_per_s"] > 0 and two["per_seed_updates_per_s"] > 0
    assert two["speedup"] == pytest.approx(2 * two["per_seed_updates_per_s"] / result["alone_updates_per_s"])
    assert two["one_at_a_time_per_seed_updates_per_s"] == pytest.approx(result["alone_updates_per_s"] / 2)
    assert result["flops_per_update"] > 0


def test_table_has_a_row_per_learner(results):
    peak = bench.matmul_flop_rate(n=64, seconds=0.05)
    iql = {**results["iql"], "fraction_of_matmul_peak": 0.5, "fraction_of_matmul_peak_per_cpu_s": 0.25}
    rows = [iql, {**iql, "algo": "td3bc"}]  # a second row, the measured one renamed
    result = {
        "backend": "cpu",
        "devices": 1,
        "cores": 2,
        "load_average": (1.0, 1.0, 1.0),
        "matmul_flop_rate": peak[0],
        "matmul_flop_rate_per_cpu_s": peak[1],
        "learners": rows,
    }
    lines = bench.format_table(result).splitlines()
    assert lines[0].split()[:3] == ["learner", "alone", "/s"] and "2 stacked /s (x)" in lines[0]
    assert [line.split()[0] for line in lines[1:3]] == ["iql", "td3bc"]
    assert "50.0%" in lines[1] and "25.0%" in lines[2]  # one device: no split rows
