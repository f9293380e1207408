"""Labels with the episodes split over two (forced host) devices equal one-device labels."""

import json
import subprocess
import sys

import numpy as np

from otpipe.labelling.ot import ot_label
from tests.helpers import with_xla_flags

SCRIPT = """
import json, sys
import jax, numpy as np
from otpipe.labelling.ot import ot_label
episodes, experts, batches = json.loads(sys.stdin.read())
as_arrays = lambda clouds: [np.asarray(c, np.float32) for c in clouds]
results = [ot_label(as_arrays(episodes), as_arrays(experts), batch_size=batch) for batch in batches]
print(json.dumps([{"devices": jax.device_count(), "rewards": [r.tolist() for r in result.rewards],
                   "iterations": result.iterations.tolist(), "chosen": result.chosen_expert.tolist()}
                  for result in results]))
"""


def walks(lengths, seed, dim=4):
    rng = np.random.default_rng(seed)
    return [np.cumsum(rng.normal(size=(n, dim)), axis=0).astype(np.float32) for n in lengths]


def label_on_two_devices(episodes, experts, batches):
    """One labelling per batch size, in one process (a process start and its compiles are most of the time)."""
    env = {**with_xla_flags("--xla_force_host_platform_device_count=2"), "JAX_PLATFORMS": "cpu"}
    payload = json.dumps([[e.tolist() for e in episodes], [e.tolist() for e in experts], batches])
    command = [sys.executable, "-c", SCRIPT]
    out = subprocess.run(command, input=payload, env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_two_devices_give_the_one_device_labels():
    # Buckets of 3 and 2 members (an odd count: the second device gets filler), two experts.
    episodes = walks([20, 30, 25, 50, 60], seed=0)
    experts = walks([30, 40], seed=1)
    batches = (1, 2)
    for batch, there in zip(batches, label_on_two_devices(episodes, experts, batches), strict=True):
        here = ot_label(episodes, experts, batch_size=batch)
        assert there["devices"] == 2
        assert there["iterations"] == here.iterations.tolist() and there["chosen"] == here.chosen_expert.tolist()
        # Equal up to float32 rounding: a device's matrix-vector products may sum in another order.
        for mine, theirs in zip(here.rewards, there["rewards"]):
            np.testing.assert_allclose(mine, np.asarray(theirs, np.float32), rtol=1e-6)
