"""The Prefect flows: the wiring of otpipe's cached tasks (`tasks`) into runs.

- `label_and_train`, `relabel`, `grid`: the flows (`prefect.yaml`'s entry points, the
  `otpipe run | relabel | grid` commands); `serve`: `make serve` (`python -m flows.serve`);
- `steps`: the steps every flow shares (dataset, experts, labels, trainings);
- `runners`: where mapped tasks run; `record`: what a flow records in MLflow, through
  `tracking` (the only module that imports mlflow); `leftovers`: what a killed flow
  left, cleaned.

Importing this package sets Prefect's defaults for otpipe (its home and results under
`$OTPIPE_HOME`) and makes every CPU core a JAX device, before either starts; values
already in the environment win.  A Dask worker imports only `tasks`.
"""

from __future__ import annotations


def configure() -> None:
    """Prefect's defaults for otpipe and every CPU core a JAX device, unless set already."""
    from otpipe import devices, workspace

    workspace.prefect_defaults()
    devices.use_cpu_cores_as_devices()


configure()  # on import: before the flows' modules import Prefect, and before JAX starts
