"""How learnable an AntMaze controller's data is: its success rate in the evaluation env
acting as the collector, by its mean action and by the collector's expected action
(`otpipe.antmaze.learnability`, which says what each means), and how far away the targets
of its own open-ground training env were (the quartiles of the distance over its steps by
its mean action: the waypoint length it was trained for).

`python -m benchmarks.antmaze_controller [--dataset antmaze-umaze] [--episodes 20]
[--waypoint-norm 3 10] [--controller RUN/snapshots/step_*.safetensors ...]`

Without `--controller` it measures the shipped controller; with it, each snapshot named
(a controller run's, to compare them before shipping one).

`--policy RUN/seedN/policy.safetensors ... --data DATASET_DIR` measures instead how closely
policies learnt from that AntMaze dataset follow its collector's expected action on its
states (`learnability.policy_fit`), with the shipped controller.

Not part of `make bench` (a minute of MuJoCo rollouts per controller, no speed ratio).
"""

from __future__ import annotations

import argparse

import numpy as np

from otpipe.antmaze import generate, learnability
from otpipe.antmaze.controller import GOAL_INPUT_NORM
from otpipe.data.schema import read_dataset
from otpipe.nn.numpy_policy import NumpyPolicy, load_actor, load_sac_actor


def load_snapshot(path: str) -> NumpyPolicy:
    try:
        return generate.checked_controller(load_sac_actor(path), path)
    except ValueError as error:
        raise SystemExit(str(error)) from None


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", default="antmaze-umaze")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--samples", type=int, default=learnability.SAMPLES, help="draws per expected action")
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument(
        "--waypoint-norm", type=float, nargs="*", default=[GOAL_INPUT_NORM], help="waypoint lengths to compare (m)"
    )
    parser.add_argument("--open-ground-episodes", type=int, default=6, help="episodes for the target distances")
    parser.add_argument("--controller", nargs="*", default=[], help="snapshots to measure (default: the shipped one)")
    parser.add_argument("--policy", nargs="*", default=[], help="learnt policies to compare with the collector")
    parser.add_argument("--data", help="the AntMaze dataset the --policy ones learnt from")
    args = parser.parse_args(argv)
    if args.policy:
        return fit(args.policy, args.data, args.seed)
    controllers = {path: load_snapshot(path) for path in args.controller} or {"shipped": generate.load_controller()}
    limit = generate.dataset_spec(args.dataset).time_limit
    print(f"{args.dataset}: episodes reaching the evaluation goal within {limit} steps, of {args.episodes}")
    for name, controller in controllers.items():
        print(name)
        for norm in args.waypoint_norm:
            acting = learnability.ways_of_acting(controller, args.samples, norm)
            rates = learnability.success_rates(args.dataset, acting, args.episodes, args.seed)
            for label, record in rates.items():
                print(f"  waypoint {norm:g} m  {label:<16} {record['reached_eval_goal_in_time']:6.1%}")
        distances = learnability.target_distances(controller, args.open_ground_episodes, args.seed)
        quartiles = "/".join(f"{q:.1f}" for q in np.percentile(distances, [25, 50, 75]))
        print(f"  open ground: target distance quartiles {quartiles} m over {distances.size} steps")


def fit(policies: list[str], data: str | None, seed: int) -> None:
    if not data:
        raise SystemExit("--policy needs --data: the AntMaze dataset the policies learnt from")
    dataset, controller = read_dataset(data), generate.load_controller()
    print(f"{data}: learnt deterministic action against the collector's expected action, per joint")
    for path in policies:
        numbers = learnability.policy_fit(load_actor(path), controller, dataset, seed=seed)
        print(
            f"{path}: mean |difference| {numbers['mean_abs_difference']:.3f}, correlation "
            f"{numbers['correlation']:.3f}, mean |action| {numbers['mean_abs_policy']:.3f} "
            f"(collector's expected {numbers['mean_abs_expected']:.3f}) over {numbers['rows']} states"
        )


if __name__ == "__main__":
    main()
