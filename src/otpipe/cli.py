"""The `otpipe` command line."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console

app = typer.Typer(no_args_is_help=True, add_completion=False, help="Reward-free offline RL by optimal transport.")
policy_app = typer.Typer(no_args_is_help=True, help="Behaviour policies: train and evaluate.")
app.add_typer(policy_app, name="policy")
console = Console(stderr=True)


@policy_app.command("train")
def policy_train(
    env: str = typer.Argument(..., help="hopper | halfcheetah | walker2d (or a gymnasium id)"),
    workdir: Path = typer.Option(..., help="run folder; an existing one is resumed"),
    steps: int = typer.Option(1_000_000, help="environment steps in total"),
    seed: int = typer.Option(0),
    eval_every: int = typer.Option(25_000),
) -> None:
    """Train a SAC behaviour policy online, checkpointing so that a rerun resumes."""
    from otpipe.agents.online import OnlineConfig, train_online
    from otpipe.envs import env_info

    cfg = OnlineConfig(env_info(env).env_id, total_steps=steps, seed=seed, eval_every=eval_every)

    def show(record: dict) -> None:
        console.print(
            f"[bold]{cfg.env_id}[/] step {record['step']:>8,}  return {record['mean_return']:9.1f}  "
            f"score {record['normalized_score']:6.1f}  ({record['elapsed_s']:.0f}s)"
        )

    train_online(cfg, workdir, on_progress=show)


def main() -> None:  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
