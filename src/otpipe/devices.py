"""Every CPU core as a JAX device, so that `shard_map` spreads label solves over the cores.

XLA runs one Sinkhorn solve (a chain of matrix-vector products) on about one core; on
a CPU-only machine JAX shows a single device, so the episodes of a labelling call would
queue on it.  `--xla_force_host_platform_device_count=N` makes the host N devices, and
the labeller's `shard_map` (`labelling.ot._solve_bucket`) runs one episode per core.
Single-device work (training, evaluation) is unaffected: it runs on device 0.

The flag only counts before JAX starts, so entry points (the `otpipe` command, the
Prefect tasks package, the label benchmark) call `use_cpu_cores_as_devices()` first;
an `XLA_FLAGS` that already sets the count wins.  Accelerators are not affected: the
flag is about the host platform only.
"""

from __future__ import annotations

import os
import sys

FLAG = "--xla_force_host_platform_device_count"


def cpu_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def cpu_seconds() -> float:
    """This process's CPU time (user + system, all threads): what it ran, not what it waited."""
    return sum(os.times()[:2])


def use_cpu_cores_as_devices() -> bool:
    """Set the host device count to the usable cores; False when too late or already set."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "jax" in sys.modules or FLAG in flags or cpu_cores() < 2:
        return False
    os.environ["XLA_FLAGS"] = f"{flags} {FLAG}={cpu_cores()}".strip()
    return True


# A compiled XLA:CPU program holds memory mappings of machine code (a tiny one about 6,
# an OT solve about 285, measured with jax 0.10), and Linux allows a process
# `vm.max_map_count` of them (65530 by default). One OT labelling compiles a program per
# padded episode length and call size, and JAX keeps them all; a grid that labelled
# dataset after dataset in one process crashed at hopper-medium-expert (LLVM "Cannot
# allocate memory", then a segfault). Dropping them costs their compiles again: the
# AntMaze grid's labelling (1M transitions in 51k episodes, most of one step, a hundred
# or so shapes) crossed a line at half the limit every few shards and then labelled
# 0.05 shards/s instead of 1. The line is at 80%, leaving ~13k mappings for what a shard
# or a training compiles before the next check.
MAP_COUNT_LIMIT_FILE = "/proc/sys/vm/max_map_count"


def memory_mappings() -> tuple[int, int] | None:
    """(this process's memory mappings, the kernel's limit), or None where it cannot tell."""
    try:
        with open("/proc/self/maps", "rb") as maps:
            used = sum(1 for _ in maps)
        with open(MAP_COUNT_LIMIT_FILE) as limit:
            return used, int(limit.read())
    except (OSError, ValueError):
        return None


def release_compiled_programs(fraction: float = 0.8) -> bool:
    """Drop JAX's compiled programs once the process holds `fraction` of its allowed
    memory mappings; the next call of each function compiles it again. True if dropped."""
    counts = memory_mappings()
    if counts is None or counts[0] < fraction * counts[1] or "jax" not in sys.modules:
        return False
    import jax

    jax.clear_caches()
    return True
