"""`use_cpu_cores_as_devices`: every core a JAX device, unless the user set a count or JAX already started."""

import os
import subprocess
import sys

SCRIPT = (
    "from otpipe.devices import use_cpu_cores_as_devices as f; a = f(); import jax; print(a, jax.device_count(), f())"
)


def devices_seen(env):
    """`(what the first call returned, the device count, what a call after JAX started returned)`."""
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, check=True)
    return out.stdout.split()


def test_cpu_cores_become_devices_unless_set_or_too_late():
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["JAX_PLATFORMS"] = "cpu"
    cores = len(os.sched_getaffinity(0))
    assert devices_seen(env) == (["True", str(cores), "False"] if cores > 1 else ["False", "1", "False"])
    env["XLA_FLAGS"] = "--xla_force_host_platform_device_count=3"  # the user's setting wins
    assert devices_seen(env) == ["False", "3", "False"]


def test_compiled_programs_are_dropped_only_when_the_process_is_short_of_mappings(monkeypatch):
    import jax
    import jax.numpy as jnp

    from otpipe import devices

    f = jax.jit(lambda x: jnp.tanh(x).sum())
    for n in range(1, 41):  # forty programs, a few mappings each
        f(jnp.ones(n))
    used, limit = devices.memory_mappings()
    assert 0 < used < limit
    # The line is put relative to what this process holds: a pytest worker that ran many
    # tests before this one may already hold more than half its allowed mappings.
    assert not devices.release_compiled_programs(fraction=min(1.0, (used + 1000) / limit))  # short of it: kept
    assert f._cache_size() >= 40
    assert devices.release_compiled_programs(fraction=used / limit / 2)  # past the line: dropped
    assert f._cache_size() == 0 and devices.memory_mappings()[0] < used
    monkeypatch.setattr(devices, "MAP_COUNT_LIMIT_FILE", "/nonexistent")
    assert devices.memory_mappings() is None and not devices.release_compiled_programs(fraction=0.0)
