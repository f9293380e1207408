"""Prefect tasks: thin adapters from (paths, configs) to otpipe calls, cached by content.

Importing this package sets Prefect's defaults for otpipe before Prefect reads its
settings (`otpipe.workspace.prefect_defaults`); values already in the environment win.
It also lets JAX see every CPU core as a device, before JAX starts, so that a label
shard's episodes are solved on all cores (`otpipe.devices`).
"""

from otpipe import devices, workspace

workspace.prefect_defaults()
devices.use_cpu_cores_as_devices()
