"""Choose the `expert` and `medium` behaviour policies from a SAC run's snapshots.

The run's own evaluations (5 episodes each) shortlist snapshots; the shortlist is
re-scored on 20 fresh episodes (selection seed), and the chosen actor is scored
once more on the reporting seed, so the number shipped is not the maximum of the
numbers looked at.

The AntMaze controller's own env (open ground, one target at a time) only shortlists:
a controller that reaches its targets there can still collect data whose expected
action walks nowhere in a maze (`otpipe.antmaze.learnability`), and the offline
learners fit that expected action. So among the shortlisted snapshots that meet the
open-ground target the one whose expected action reaches antmaze-umaze's goal most
often is shipped.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from otpipe.antmaze import learnability
from otpipe.evaluation import evaluate
from otpipe.io import atomic_path, file_sha256, write_text_atomic
from otpipe.nn.numpy_policy import load_sac_actor

# Normalized scores; the AntMaze controller's is its success rate in percent (AntGoalReaching-v0).
TARGETS = {"expert": (75.0, float("inf")), "medium": (30.0, 60.0), "controller": (90.0, float("inf"))}
MEDIUM_AIM = 45.0
SELECTION_SEED, REPORT_SEED = 1, 0
CONTROLLER_MAZE = "antmaze-umaze"
CONTROLLER_SHORTLIST = 5


def _history(workdir: Path) -> list[dict]:
    return [json.loads(line) for line in (workdir / "history.jsonl").read_text().splitlines()]


def _snapshot(workdir: Path, step: int) -> Path:
    return workdir / "snapshots" / f"step_{step:09d}.safetensors"


def shortlist(history: list[dict], level: str, size: int = 3) -> list[int]:
    if level == "expert":
        ranked = sorted(history, key=lambda r: -r["normalized_score"])
    elif level == "controller":
        # Success rates tie at 100 early; among equals the longer-trained snapshot walks better.
        ranked = sorted(history, key=lambda r: (-r["normalized_score"], -r["step"]))
    else:
        ranked = sorted(history, key=lambda r: abs(r["normalized_score"] - MEDIUM_AIM))
    return [r["step"] for r in ranked[:size]]


def own_env_score(policy, episodes: int) -> float:
    return evaluate(policy.metadata["env_id"], policy.mean_action, episodes, SELECTION_SEED).normalized_score


def maze_success(policy, episodes: int) -> float:
    """How often the data's expected action reaches `CONTROLLER_MAZE`'s goal, in percent."""
    acting = {learnability.EXPECTED: learnability.expected_action(policy)}
    record = learnability.success_rates(CONTROLLER_MAZE, acting, episodes, SELECTION_SEED)[learnability.EXPECTED]
    return 100.0 * record["reached_eval_goal_in_time"]


def choose(workdir: str | Path, level: str, episodes: int = 20, size: int = 3) -> tuple[int, dict]:
    """The snapshot step chosen for `level` and its selection record."""
    workdir = Path(workdir)
    lo, hi = TARGETS[level]
    if level == "controller":
        size = max(size, CONTROLLER_SHORTLIST)
    policies = {step: load_sac_actor(_snapshot(workdir, step)) for step in shortlist(_history(workdir), level, size)}
    scored = {step: own_env_score(policy, episodes) for step, policy in policies.items()}
    selection = {"normalized_scores": scored}
    if level == "controller":
        meeting = [s for s in scored if scored[s] >= lo] or [max(scored, key=scored.get)]
        maze = {step: maze_success(policies[step], episodes) for step in meeting}
        best = max(maze, key=lambda s: (maze[s], s))  # among equals the longer-trained
        selection["maze"] = {"dataset": CONTROLLER_MAZE, "acting_by": learnability.EXPECTED, "success": maze}
    elif level == "expert":
        best = max(scored, key=scored.get)
    else:
        inside = [s for s in scored if lo <= scored[s] <= hi] or list(scored)
        best = min(inside, key=lambda s: abs(scored[s] - MEDIUM_AIM))
    return best, selection


def ship(workdir: str | Path, family: str, level: str, out_dir: str | Path, command: str, episodes: int = 20) -> dict:
    """Copy the chosen snapshot to `out_dir/{family}-{level}.safetensors` with its record."""
    workdir, out_dir = Path(workdir), Path(out_dir)
    step, selection = choose(workdir, level, episodes)
    source = _snapshot(workdir, step)
    policy = load_sac_actor(source)
    result = evaluate(policy.metadata["env_id"], policy.mean_action, episodes, REPORT_SEED)
    name = f"{family}-{level}"
    target = out_dir / f"{name}.safetensors"
    with atomic_path(target) as tmp:
        shutil.copyfile(source, tmp)
    progress = json.loads((workdir / "progress.json").read_text())
    record = {
        "name": name,
        "env_id": policy.metadata["env_id"],
        "algo": "SAC (tanh-Gaussian, automatic temperature)",
        "seed": policy.metadata["seed"],
        "snapshot_step": step,
        "run_steps": progress["step"],
        "hidden": policy.metadata["hidden"],
        "sha256": file_sha256(target),
        "target": {"min": TARGETS[level][0], "max": TARGETS[level][1]},
        "selection": {"seed": SELECTION_SEED, "episodes": episodes, **selection},  # json writes the step keys as text
        "evaluation": {"seed": REPORT_SEED, **result.as_dict()},
        "learning_curve": [(r["step"], round(r["normalized_score"], 2)) for r in _history(workdir)],
        "command": command,
    }
    write_text_atomic(target.with_suffix(".json"), json.dumps(record, indent=2) + "\n")
    return record
