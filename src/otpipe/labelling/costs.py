"""Ground costs between two clouds of atoms: *what is compared*.

A cost is a plain function `(x: (n, d), y: (m, d)) -> (n, m)` written in JAX so that
it fuses into the jitted solver.  Any such function can be passed where a cost name
is accepted; the names below are the ones configs use.

All costs work on differences or normalised dot products directly instead of the
`|x|^2 + |y|^2 - 2<x, y>` expansion: the expansion cancels catastrophically in
float32, so identical atoms would get a cost of ~1e-3 instead of 0, and at
epsilon = 0.01 that is already a visible change of the plan.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

CostFn = Callable[[jax.Array, jax.Array], jax.Array]

COSINE_RIDGE = 1e-8


def cosine(x: jax.Array, y: jax.Array) -> jax.Array:
    """`1 - <x, y> / (|x| |y| + 1e-8)`, in [0, 2]; a zero vector is at distance 1 from anything.

    The ridge is the reference implementation's; it is what keeps zero observations
    (a padded or reset state) finite.
    """
    x_norm = jnp.linalg.norm(x, axis=-1)
    y_norm = jnp.linalg.norm(y, axis=-1)
    return 1.0 - (x @ y.T) / (x_norm[:, None] * y_norm[None, :] + COSINE_RIDGE)


def sqeuclidean(x: jax.Array, y: jax.Array) -> jax.Array:
    """`|x - y|^2` (the p = 2 ground cost)."""
    diff = x[:, None, :] - y[None, :, :]
    return jnp.sum(diff * diff, axis=-1)


def euclidean(x: jax.Array, y: jax.Array) -> jax.Array:
    """`|x - y|` (the p = 1 ground cost)."""
    return jnp.sqrt(sqeuclidean(x, y))


COSTS: dict[str, CostFn] = {"cosine": cosine, "euclidean": euclidean, "sqeuclidean": sqeuclidean}


def get_cost(cost: str | CostFn) -> CostFn:
    """The cost function for a name in `COSTS`, or `cost` itself when it is callable."""
    if callable(cost):
        return cost
    try:
        return COSTS[cost]
    except KeyError:
        raise ValueError(f"unknown cost {cost!r}; expected one of {sorted(COSTS)} or a function") from None
