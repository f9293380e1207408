"""OT labelling benchmark: the reference formulation against otpipe's labeller, in one process.

`label_bench()` generates small hopper-medium-expert, hopper-random and
halfcheetah-random datasets (shipped policies / random actions, so no download) and,
per group of episodes, times

* the *reference formulation*: ott-jax `PointCloud(x, y, cost_fn=costs.Cosine(),
  epsilon=0.01)`, `LinearProblem`, `Sinkhorn(max_iterations=100, threshold=1e-9,
  lse_mode=True)` (the threshold is never reached: always 100 iterations), one jit
  call per episode, per-step cost `sum_j P_tj C_tj`;
* otpipe's labeller: `ot_label(episodes, experts, threshold=...)` on the whole
  group, as a label shard is labelled (padding, solve, rewards; the episodes spread
  over the devices, which `otpipe.devices` makes one per CPU core),

alternately, group by group, so that a loaded machine slows both alike.  Compile
time is excluded (every shape is run once before it is timed).  Both are scored
against the converged float64 solution of the same problem (uniform weights 1/T and
1/T_e), solved by `converged_step_costs`: the max over steps of the relative reward
error, with OTR's MuJoCo squashing `5 exp(-5 T c_t / d)`.

The groups: hopper episodes of 1000 steps and shorter ones against the dataset's best
episode; hopper-random episodes (tens of steps) against the same expert;
halfcheetah-random episodes (1000 steps, d = 17) against that dataset's best episode;
and hopper 1000-step episodes against the 10 best episodes (ten reference solves).

Run `otpipe bench label` (or `python -m otpipe.bench_label`) for the table and a JSON line.
"""

from __future__ import annotations

import functools
import json
import os
import resource
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy.special import logsumexp

EPSILON = 0.01
ALPHA = BETA = 5.0


# ------------------------------------------------------------------ float64 reference


def cosine_cost64(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """OTR's cosine cost `1 - <x, y> / (|x| |y| + 1e-8)` in float64."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    norms = np.linalg.norm(x, axis=1)[:, None] * np.linalg.norm(y, axis=1)[None, :]
    return 1.0 - x @ y.T / (norms + 1e-8)


def converged_step_costs(
    x: np.ndarray, y: np.ndarray, epsilon: float = EPSILON, tol: float = 1e-10, warmup: int = 10, max_newton: int = 100
) -> tuple[np.ndarray, dict]:
    """`c_t = sum_j P_tj C_tj` of the converged plan, in float64, independent of the JAX solvers.

    Plain log-domain Sinkhorn needs 30k to >200k iterations to an L1 marginal error
    of 1e-10 on hopper episodes (a few near-1 eigenvalues), so after `warmup`
    log-domain Sinkhorn iterations this takes Newton steps on the semi-dual in g
    (f the exact soft c-transform, so rows stay exact): the Hessian
    `diag(P^T 1) - P^T diag(1/a) P` is solved densely and a backtracking line search
    on the dual objective keeps every step an ascent.  5-12 steps reach `tol`.
    Returns the step costs and `{"newton_steps", "marginal_error", "converged"}`.
    """
    C = cosine_cost64(x, y)
    n, m = C.shape
    log_a, log_b = np.full(n, -np.log(n)), np.full(m, -np.log(m))
    a, b = np.exp(log_a), np.exp(log_b)

    def c_transform(g):
        return epsilon * (log_a - logsumexp((g[None, :] - C) / epsilon, axis=1))

    g = np.zeros(m)
    for _ in range(warmup):
        f = c_transform(g)
        g = epsilon * (log_b - logsumexp((f[:, None] - C) / epsilon, axis=0))
    f = c_transform(g)
    dual = a @ f + b @ g
    steps, error = 0, np.inf
    for steps in range(max_newton + 1):
        P = np.exp((f[:, None] + g[None, :] - C) / epsilon)
        column = P.sum(0)
        error = float(np.abs(column - b).sum())
        if error <= tol or steps == max_newton:
            break
        hessian = np.diag(column) - P.T @ (P / a[:, None])
        hessian += column.mean() * (np.ones((m, m)) + 1e-10 * np.eye(m))  # the null direction g + const
        try:
            step = epsilon * np.linalg.solve(hessian, b - column)
        except np.linalg.LinAlgError:
            step = epsilon * np.linalg.lstsq(hessian, b - column, rcond=None)[0]
        slope, t = (b - column) @ step, 1.0  # the dual's gradient in g is b - P^T 1
        while True:
            f_new = c_transform(g + t * step)
            dual_new = a @ f_new + b @ (g + t * step)
            if dual_new >= dual + 1e-4 * t * slope or t < 1e-10:
                break
            t *= 0.5
        g, f, dual = g + t * step, f_new, dual_new
    P = np.exp((f[:, None] + g[None, :] - C) / epsilon)
    return (P * C).sum(1), {"newton_steps": steps, "marginal_error": error, "converged": error <= tol}


def otr_rewards(step_cost: np.ndarray, dim: int) -> np.ndarray:
    """OTR's MuJoCo squashing `alpha exp(-beta T c_t / d)` (T = len(step_cost))."""
    step_cost = np.asarray(step_cost, np.float64)
    return ALPHA * np.exp(-BETA * len(step_cost) * step_cost / dim)


def max_relative_error(rewards: np.ndarray, exact: np.ndarray) -> float:
    return float(np.max(np.abs(np.asarray(rewards, np.float64) - exact) / np.abs(exact)))


# -------------------------------------------------------------- reference formulation


@functools.cache
def reference_step_cost_fn(iterations: int = 100):
    """The reference formulation, jitted: `(x, y) -> c_t` after `iterations` ott-jax iterations."""
    import jax
    import jax.numpy as jnp
    from ott.geometry import costs, pointcloud
    from ott.problems.linear import linear_problem
    from ott.solvers.linear import sinkhorn

    solver = sinkhorn.Sinkhorn(max_iterations=iterations, threshold=1e-9, lse_mode=True)

    @jax.jit
    def step_cost(x, y):
        geom = pointcloud.PointCloud(x, y, cost_fn=costs.Cosine(), epsilon=EPSILON)
        out = solver(linear_problem.LinearProblem(geom))
        return jnp.sum(out.matrix * geom.cost_matrix, axis=1)

    return step_cost


# ------------------------------------------------------------------------------ data


def _episodes(path: Path) -> tuple[list[np.ndarray], list[int]]:
    """Observations per episode and the episode indices ranked by return (best first)."""
    from otpipe.data.experts import top_k_episode_ids
    from otpipe.data.schema import read_dataset

    dataset = read_dataset(path)
    ids, starts, lengths = dataset.episode_bounds()
    obs = dataset.column("observation").astype(np.float32)
    episodes = [obs[s : s + n] for s, n in zip(starts, lengths)]
    position = {int(i): k for k, i in enumerate(ids)}
    ranked = [position[int(i)] for i in top_k_episode_ids(dataset, len(ids))]
    return episodes, ranked


def _make(name: str, root: Path, transitions: int, seed: int) -> Path:
    from otpipe.data.generate import make_dataset

    path = root / f"{name}-{transitions}-{seed}"
    if not (path / "dataset.json").exists():
        make_dataset(name, path, transitions=transitions, seed=seed)
    return path


def _spread(indices: list[int], lengths: list[int], count: int) -> list[int]:
    """`count` of `indices` with lengths spread from the shortest to the longest."""
    order = sorted(indices, key=lambda i: (lengths[i], i))
    if len(order) <= count:
        return order
    return [order[k] for k in np.linspace(0, len(order) - 1, count).round().astype(int)]


# --------------------------------------------------------------------------- timing


def _timed(fn):
    start = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - start


def _run_group(episodes, experts, thresholds, repeats, exact_for, reference_iterations, dim, check_every):
    """Time the group both ways, alternately; score the first `exact_for` episodes in float64.

    The reference runs one jit call per episode and expert; otpipe labels the whole
    group in one `ot_label` call, as a label shard does (its episodes spread over the
    devices).  Times are per episode: the median over `repeats` of the group's time
    divided by its size.
    """
    import jax

    from otpipe.labelling.ot import ot_label

    reference = reference_step_cost_fn(reference_iterations)
    ys = [jax.device_put(e) for e in experts]
    xs = [jax.device_put(e) for e in episodes]

    def run_reference():
        return [[np.asarray(jax.block_until_ready(reference(x, y))) for y in ys] for x in xs]

    def run_labeller(threshold):
        return ot_label(episodes, experts, threshold=threshold, check_every=check_every)

    ref_costs = run_reference()  # compiles every shape
    results = {thr: run_labeller(thr) for thr in thresholds}
    ref_times, our_times = [], {thr: [] for thr in thresholds}
    for _ in range(repeats):
        ref_times.append(_timed(run_reference)[1] / len(episodes))
        for thr in thresholds:
            our_times[thr].append(_timed(lambda: run_labeller(thr))[1] / len(episodes))

    rows = []
    for k, episode in enumerate(episodes):
        row = {
            "T": len(episode),
            "iterations": {thr: int(r.iterations[k].max()) for thr, r in results.items()},
            "converged": {thr: bool(r.converged[k].all()) for thr, r in results.items()},
        }
        if k < exact_for:
            exact = [converged_step_costs(episode, e) for e in experts]
            exact_rewards = [otr_rewards(c, dim) for c, _ in exact]
            best = int(np.argmax([r.sum() for r in exact_rewards]))  # the expert OTR keeps
            ref_rewards = [otr_rewards(c, dim) for c in ref_costs[k]]
            ref_best = int(np.argmax([r.sum() for r in ref_rewards]))
            row["exact_converged"] = all(info["converged"] for _, info in exact)
            row["reference_error"] = max_relative_error(ref_rewards[ref_best], exact_rewards[best])
            row["otpipe_error"] = {thr: max_relative_error(r.rewards[k], exact_rewards[best]) for thr, r in results.items()}
        rows.append(row)

    def stat(key, thr=None, reduce=np.mean, rows=rows):
        values = [r[key] if thr is None else r[key][thr] for r in rows if key in r]
        return float(reduce(values)) if values else None

    reference_ms = 1e3 * float(np.median(ref_times))
    summary = {
        "episodes": len(rows),
        "experts": len(experts),
        "lengths": sorted({r["T"] for r in rows}),
        "expert_lengths": [len(e) for e in experts],
        "reference_ms": reference_ms,
        "reference_max_error": stat("reference_error", reduce=np.max),
        "scored_episodes": sum("reference_error" in r for r in rows),
        "otpipe": {},
    }
    for thr in thresholds:
        ms = 1e3 * float(np.median(our_times[thr]))
        summary["otpipe"][f"{thr:g}"] = {
            "ms": ms,
            "ratio": reference_ms / ms,
            "max_error": stat("otpipe_error", thr, np.max),
            "iterations_mean": stat("iterations", thr),
            "iterations_max": stat("iterations", thr, np.max),
            "all_converged": all(r["converged"][thr] for r in rows),
        }
    summary["exact_all_converged"] = all(r.get("exact_converged", True) for r in rows)
    return summary


def label_bench(
    workdir: str | Path | None = None,
    *,
    seed: int = 0,
    thresholds: Sequence[float] = (1e-4,),
    check_every: int | None = None,
    hopper_transitions: int = 15_000,
    random_transitions: int = 3_000,
    cheetah_transitions: int = 4_000,
    long_episodes: int = 4,
    shorter_episodes: int = 2,
    short_episodes: int = 6,
    ten_expert_episodes: int = 2,
    exact_episodes: int = 2,
    repeats: int = 3,
    reference_iterations: int = 100,
) -> dict:
    """Reference formulation vs otpipe's labeller per episode group; see the module docstring.

    workdir: where the datasets are generated (kept, and reused by a later run with
      the same sizes); a temporary folder when None.
    thresholds: the labeller's marginal-error thresholds to time (each a full run).
    check_every: the labeller's `check_every` (None: `OTConfig`'s default).
    *_episodes: how many episodes each group times; `exact_episodes` of every group
      (all of the short ones) are scored against the float64 solution.
    Returns a JSON-able dict: per group the mean ms per episode of both, their ratio,
    the max relative reward errors, iterations and convergence; peak RSS; the load.
    """
    import jax

    started = time.perf_counter()
    load_before = os.getloadavg()
    thresholds = tuple(float(t) for t in thresholds)
    with tempfile.TemporaryDirectory() as scratch:
        root = Path(workdir) if workdir is not None else Path(scratch)
        root.mkdir(parents=True, exist_ok=True)
        hopper, hopper_rank = _episodes(_make("hopper-medium-expert", root, hopper_transitions, seed))
        random_hopper, _ = _episodes(_make("hopper-random", root, random_transitions, seed))
        cheetah, cheetah_rank = _episodes(_make("halfcheetah-random", root, cheetah_transitions, seed))
    data_s = time.perf_counter() - started

    expert = hopper[hopper_rank[0]]
    hopper_lengths = [len(e) for e in hopper]
    candidates = hopper_rank[1:]
    hopper_long = [i for i in candidates if hopper_lengths[i] == 1000][:long_episodes]
    hopper_shorter = _spread([i for i in candidates if hopper_lengths[i] < 1000], hopper_lengths, shorter_episodes)
    random_lengths = [len(e) for e in random_hopper]
    short = _spread(list(range(len(random_hopper))), random_lengths, short_episodes)
    cheetah_long = [i for i in cheetah_rank[1:] if len(cheetah[i]) == 1000][:long_episodes]
    ten = [hopper[i] for i in hopper_rank[:10]]
    ten_long = [i for i in candidates if hopper_lengths[i] == 1000 and i not in hopper_rank[:10]]
    ten_long = (ten_long or hopper_long)[:ten_expert_episodes]

    common = dict(thresholds=thresholds, repeats=repeats, reference_iterations=reference_iterations, check_every=check_every)
    groups = {}
    groups["hopper, 1000 steps"] = _run_group(
        [hopper[i] for i in hopper_long], [expert], exact_for=exact_episodes, dim=11, **common
    )
    groups["hopper, < 1000 steps"] = _run_group(
        [hopper[i] for i in hopper_shorter], [expert], exact_for=exact_episodes, dim=11, **common
    )
    groups["hopper-random (short)"] = _run_group(
        [random_hopper[i] for i in short], [expert], exact_for=len(short), dim=11, **common
    )
    groups["halfcheetah, 1000 steps"] = _run_group(
        [cheetah[i] for i in cheetah_long], [cheetah[cheetah_rank[0]]], exact_for=exact_episodes, dim=17,
        **common,
    )  # fmt: skip
    if ten_expert_episodes > 0:
        groups["hopper, 1000 steps, 10 experts"] = _run_group(
            [hopper[i] for i in ten_long], ten, exact_for=0, dim=11, **common
        )

    return {
        "bench": "label",
        "epsilon": EPSILON,
        "reference": f"ott-jax {_version('ott-jax')} PointCloud/Cosine, lse_mode, {reference_iterations} iterations, one jit call per episode",
        "otpipe": {"thresholds": list(thresholds), "check_every": check_every, "solver": _solver_name(thresholds[0])},
        "groups": groups,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "load_average": {"before": load_before[0], "after": os.getloadavg()[0]},
        "cpu_count": os.cpu_count(),
        "backend": jax.default_backend(),
        "devices": jax.device_count(),
        "jax": jax.__version__,
        "data_s": data_s,
        "wall_s": time.perf_counter() - started,
    }


def _version(package: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(package)
    except PackageNotFoundError:
        return "?"


def _solver_name(threshold: float) -> str:
    from otpipe.labelling.ot import OTConfig

    return type(OTConfig(threshold=threshold).solver()).__name__


def format_label_bench(result: dict) -> str:
    """The print-ready table of `label_bench`'s result."""
    lines = [
        f"OT labelling, epsilon {result['epsilon']}: reference = {result['reference']}",
        f"otpipe = ot_label with {result['otpipe']['solver']}, check_every {result['otpipe']['check_every'] or 'default'}; "
        f"errors: max relative reward error vs converged float64 (first episodes of each group)",
        f"{'group':32s} {'eps':>4s} {'T':>11s} {'ref ms':>8s} {'ref err':>8s} {'thresh':>7s} {'ms':>7s} "
        f"{'ratio':>6s} {'err':>8s} {'iters':>9s} conv",
    ]
    for name, g in result["groups"].items():
        lengths = f"{min(g['lengths'])}-{max(g['lengths'])}" if g["lengths"] else "-"
        ref_err = "-" if g["reference_max_error"] is None else f"{g['reference_max_error']:.1e}"
        for k, (thr, o) in enumerate(g["otpipe"].items()):
            err = "-" if o["max_error"] is None else f"{o['max_error']:.1e}"
            head = f"{name:32s} {g['episodes']:4d} {lengths:>11s} {g['reference_ms']:8.1f} {ref_err:>8s}"
            head = head if k == 0 else " " * len(head)
            lines.append(
                f"{head} {thr:>7s} {o['ms']:7.1f} {o['ratio']:6.1f} {err:>8s} "
                f"{o['iterations_mean']:5.0f}/{o['iterations_max']:<3.0f} {'yes' if o['all_converged'] else 'NO'}"
            )
    lines.append(
        f"peak RSS {result['peak_rss_mb']:.0f} MB; load average {result['load_average']['before']:.2f} -> "
        f"{result['load_average']['after']:.2f} on {result['cpu_count']} CPUs ({result['backend']}, {result['devices']} devices); "
        f"data {result['data_s']:.0f} s, total {result['wall_s']:.0f} s"
    )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> dict:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workdir", default=None)
    parser.add_argument("--thresholds", default="1e-4", help="comma-separated marginal-error thresholds")
    parser.add_argument("--check-every", type=int, default=None)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--long-episodes", type=int, default=4)
    parser.add_argument("--exact-episodes", type=int, default=2)
    parser.add_argument("--ten-expert-episodes", type=int, default=2)
    args = parser.parse_args(argv)
    result = label_bench(
        args.workdir,
        thresholds=[float(t) for t in args.thresholds.split(",")],
        check_every=args.check_every,
        repeats=args.repeats,
        long_episodes=args.long_episodes,
        exact_episodes=args.exact_episodes,
        ten_expert_episodes=args.ten_expert_episodes,
    )
    print(format_label_bench(result))
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    from otpipe.devices import use_cpu_cores_as_devices

    use_cpu_cores_as_devices()
    main()
