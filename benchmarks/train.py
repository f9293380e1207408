"""Training speed: seeds stacked in one compiled program against one seed at a time, and
each learner's use of the machine's matmul FLOP rate.

For IQL, TD3+BC and DemoDICE (paper configs, Hopper's shapes, 100k transitions) it
prints per-seed updates/s with 2, 4 and 8 seeds stacked (`otpipe.agents.loop`: one
`jax.vmap`-ed update per step) against one seed at a time, and the speed-up
(seed-updates per second, stacked over alone).  Stacks run on one device and, where
JAX has several, also split over them as training places them: run as a script or
by `python -m benchmarks`, a CPU's cores are made devices, as `otpipe` does.  It also
prints the fraction of the machine's float32 matmul FLOP rate one seed alone reaches
(FLOPs per update from XLA's cost analysis of the compiled update).  Timings
alternate between the configurations and report medians, so that a load that comes
and goes on a shared machine affects all alike.  A JSON line with every number
follows the table.

    PYTHONPATH=src:. python -m benchmarks.train [--seconds 1.5] [--repeats 3] [--learners iql,td3bc,demodice]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence

if __name__ == "__main__":  # as `otpipe` and `python -m benchmarks` do, before JAX starts
    from otpipe.devices import use_cpu_cores_as_devices

    use_cpu_cores_as_devices()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from otpipe.agents import loop  # noqa: E402
from otpipe.agents.registry import make_learner  # noqa: E402
from otpipe.devices import cpu_cores, cpu_seconds  # noqa: E402

WIDTHS = (1, 2, 4, 8)
ROWS, OBS_DIM, ACT_DIM = 100_000, 11, 3  # Hopper's dims
EXPERTS_PER, EPISODE_LENGTH = 50, 1000  # DemoDICE: an expert row per 50 unlabeled ones, 1000-step episodes


def _rate(amount: float, cpu_s: float) -> float:
    # CPU time is counted in clock ticks: a very short timing may have none.
    return amount / cpu_s if cpu_s > 0 else float("nan")


def _median_of_finite(values: list[float]) -> float:
    finite = [v for v in values if np.isfinite(v)]
    return float(np.median(finite)) if finite else float("nan")


def matmul_flop_rate(n: int = 1024, seconds: float = 1.0) -> tuple[float, float]:
    """Sustained float32 FLOPs of an n x n matmul (the ceiling for dense MLP work) per
    second of wall time and per second of this process's CPU time."""
    x = jnp.asarray(np.random.default_rng(0).standard_normal((n, n)), jnp.float32)
    f = jax.jit(lambda a: a @ a)
    f(x).block_until_ready()
    reps, t0, c0 = 0, time.perf_counter(), cpu_seconds()
    while time.perf_counter() - t0 < seconds:
        f(x).block_until_ready()
        reps += 1
    flops = 2.0 * n**3 * reps
    return flops / (time.perf_counter() - t0), _rate(flops, cpu_seconds() - c0)


def synthetic_data(algo: str, rows: int = ROWS, seed: int = 0) -> dict[str, np.ndarray]:
    """Random arrays of the shapes `algo` trains on: labelled transitions, or DemoDICE's
    unlabeled and expert transitions (a fiftieth as many) and initial states."""
    rng = np.random.default_rng(seed)
    obs = lambda n: rng.standard_normal((n, OBS_DIM)).astype(np.float32)
    act = lambda n: rng.uniform(-0.99, 0.99, (n, ACT_DIM)).astype(np.float32)
    if algo == "demodice":
        data = {"observation": obs(rows), "action": act(rows), "next_observation": obs(rows)}
        data.update({f"expert_{k}": v[: max(1, rows // EXPERTS_PER)] for k, v in data.items()})
        data["init_observation"] = obs(max(1, rows // EPISODE_LENGTH))
        return data
    return {
        "observation": obs(rows),
        "action": act(rows),
        "reward": rng.standard_normal(rows).astype(np.float32),
        "mask": np.ones(rows, np.float32),
        "next_observation": obs(rows),
    }


def update_flops(learner, data) -> float:
    """FLOPs of one update of one seed, from XLA's cost analysis of the compiled update."""
    stack, device = loop.start(learner, data, [0])
    compiled = jax.jit(lambda s, d: loop.update_stack(learner, d, s)).lower(stack, device).compile()
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    return float(cost.get("flops", float("nan")))


def stack_rates(
    algo: str, seconds: float, repeats: int, widths: tuple[int, ...] = WIDTHS, config=None, rows: int = ROWS
) -> dict:
    """Per-seed updates/s of one seed alone (fused, and one jit call per update) and of every
    stack width, on one device and, where there are several, split over them as training
    does (`otpipe.agents.loop.place`); `config` overrides the paper's settings (the tests
    use tiny ones)."""
    learner = make_learner(algo, 1_000_000, config)
    data = synthetic_data(algo, rows)
    one = jax.local_devices()[:1]
    configs = {("alone", 1): (one, True), ("per-call", 1): (one, False)}
    for w in widths:
        if w > 1:
            configs[("one device", w)] = (one, True)
            if len(loop.seed_devices(w)) > 1:
                configs[("split", w)] = (loop.seed_devices(w), True)
    runs, updates = {}, {}
    for key, (devices, fused) in configs.items():  # compile, warm up, and size each timing
        stack, device = loop.start(learner, data, range(key[1]), devices)
        stack, _, _ = loop.run_chunk(stack, device, 2, learner, fused)
        t0 = time.perf_counter()
        stack, _, _ = loop.run_chunk(stack, device, 5, learner, fused)
        updates[key] = max(5, int(seconds * 5 / (time.perf_counter() - t0)))
        runs[key] = (stack, device)
    rates, cpu_rates = {key: [] for key in runs}, {key: [] for key in runs}
    for _ in range(repeats):
        for key, (stack, device) in runs.items():
            t0, c0 = time.perf_counter(), cpu_seconds()
            stack, _, _ = loop.run_chunk(stack, device, updates[key], learner, configs[key][1])
            rates[key].append(updates[key] / (time.perf_counter() - t0))
            cpu_rates[key].append(_rate(updates[key], cpu_seconds() - c0))
            runs[key] = (stack, device)
    median = {key: float(np.median(r)) for key, r in rates.items()}
    alone = median[("alone", 1)]

    def stacked(placement: str) -> dict:
        return {
            w: {
                "devices": len(configs[(placement, w)][0]),
                "per_seed_updates_per_s": median[(placement, w)],
                "one_at_a_time_per_seed_updates_per_s": alone / w,
                "speedup": w * median[(placement, w)] / alone,
            }
            for placement_, w in median
            if placement_ == placement
        }

    return {
        "algo": algo,
        "batch_size": learner.config.batch_size,
        "alone_updates_per_s": alone,
        "alone_updates_per_cpu_s": _median_of_finite(cpu_rates[("alone", 1)]),
        "alone_per_update_calls_updates_per_s": median[("per-call", 1)],
        "stacked": stacked("one device"),
        "stacked_split": stacked("split"),
        "flops_per_update": update_flops(learner, data),
    }


def bench(learners: list[str], seconds: float = 1.5, repeats: int = 3) -> dict:
    peaks = [matmul_flop_rate()]
    results = []
    for algo in learners:
        results.append(stack_rates(algo, seconds, repeats))
        peaks.append(matmul_flop_rate())
    peak, cpu_peak = float(np.median([p[0] for p in peaks])), _median_of_finite([p[1] for p in peaks])
    for r in results:
        r["fraction_of_matmul_peak"] = r["alone_updates_per_s"] * r["flops_per_update"] / peak
        # Per CPU-second, both: how well the update uses the cores it gets, load or not.
        r["fraction_of_matmul_peak_per_cpu_s"] = r["alone_updates_per_cpu_s"] * r["flops_per_update"] / cpu_peak
    return {
        "bench": "train",
        "backend": jax.default_backend(),
        "device": str(jax.devices()[0]),
        "devices": len(jax.local_devices()),
        "cores": cpu_cores(),
        "load_average": os.getloadavg() if hasattr(os, "getloadavg") else None,
        "matmul_flop_rate": peak,
        "matmul_flop_rate_per_cpu_s": cpu_peak,
        "matmul_flop_rates": peaks,
        "learners": results,
    }


def format_table(result: dict) -> str:
    widths = list(result["learners"][0]["stacked"])
    head = ["learner", "alone /s", *(f"{w} stacked /s (x)" for w in widths)]
    head += ["GFLOP/upd", "of peak", "(CPU time)", "per-call /s"]
    cell = lambda s: f"{s['per_seed_updates_per_s']:.0f} ({s['speedup']:.2f}x)"
    rows = []
    for r in result["learners"]:
        rows.append([r["algo"], f"{r['alone_updates_per_s']:.0f}", *(cell(s) for s in r["stacked"].values())])
        rows[-1] += [f"{r['flops_per_update'] / 1e9:.3f}", f"{r['fraction_of_matmul_peak']:.1%}"]
        rows[-1] += [f"{r['fraction_of_matmul_peak_per_cpu_s']:.1%}"]
        rows[-1] += [f"{r['alone_per_update_calls_updates_per_s']:.0f}"]
        split = r["stacked_split"]
        if split:
            devices = "/".join(sorted({str(s["devices"]) for s in split.values()}))
            cells = [cell(split[w]) if w in split else "-" for w in widths]
            rows.append([f"  split over {devices} devices", "", *cells])
    rows = [row + [""] * (len(head) - len(row)) for row in rows]
    sizes = [max(len(str(x)) for x in col) for col in zip(head, *rows)]

    def line(cells):
        rest = (str(c).rjust(n) for c, n in zip(cells[1:], sizes[1:]))
        return "  ".join([str(cells[0]).ljust(sizes[0]), *rest])

    load = "?" if result["load_average"] is None else ", ".join(f"{x:.1f}" for x in result["load_average"])
    peak, cpu_peak = result["matmul_flop_rate"] / 1e9, result["matmul_flop_rate_per_cpu_s"] / 1e9
    notes = [
        "per-seed updates/s: one seed alone, N seeds stacked on one device (and split over the devices);",
        "(x): seed-updates/s stacked over one seed at a time.",
        f"{result['backend']}, {result['devices']} device(s), {result['cores']} cores, load average {load}; "
        f"matmul peak {peak:.0f} GFLOP/s ({cpu_peak:.0f} per CPU-second).",
        "'of peak': one seed alone, fused, against the matmul peak; '(CPU time)': the same, both per CPU-second",
        "of this process (what it ran, not what it waited); 'per-call': one seed, one jit call per update.",
    ]
    return "\n".join([line(head), *map(line, rows), *notes])


def main(argv: Sequence[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.train", description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=1.5, help="length of each timing")
    parser.add_argument("--repeats", type=int, default=3, help="timings per configuration (median)")
    parser.add_argument("--learners", default="iql,td3bc,demodice")
    args = parser.parse_args(argv)
    result = bench(args.learners.split(","), args.seconds, args.repeats)
    print(format_table(result))
    sys.stdout.write(json.dumps(result) + "\n")
    return result


if __name__ == "__main__":
    main()
