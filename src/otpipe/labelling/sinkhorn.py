"""Entropic optimal transport between two weighted clouds: *how it is solved*.

`Sinkhorn` is a small, frozen (hashable, so usable as a static jit argument) solver:
`solver(cost_matrix, a, b, epsilon) -> SinkhornOutput`.  Anything with that call
signature that is pure JAX (jit- and vmap-able) can replace it in the labeller, which
is how a faster solver (kernel-domain scaling, Anderson acceleration, ...) slots in.

The problem solved is the balanced entropic OT problem at *absolute* epsilon

    min_P <P, C> - epsilon H(P)   s.t.   P 1 = a,  P^T 1 = b,

with the plan `P_ij = exp((f_i + g_j - C_ij) / epsilon)` (`SinkhornOutput.log_plan`).
The iterations are the textbook log-domain Sinkhorn updates from f = 0, in ott-jax's
order (g from f, then f from g), so a fixed budget reproduces ott-jax; after every
iteration the row marginal is exact and the column marginal carries the whole error:
`marginal_error` is its L1 norm `sum_j |P^T 1 - b|_j`.

Zero weights mark padding: their potentials are -inf, their rows/columns of P are 0,
so a problem padded to a bucket shape has exactly the solution of the unpadded one.

Float32 notes.  Everything stays in the log domain (at epsilon = 0.01 the kernel
`exp(-C / epsilon)` underflows for costs above ~0.9).  The cost is first reduced by
its row and column minima, and after every iteration the potentials are re-centred
(u - c, v + c); neither changes P nor the trajectory, but both keep the numbers the
iterations add up near 0 instead of near `C / epsilon ~ 100`, which brings the
reachable float32 marginal error from ~1e-5 down to ~1e-7, under the default
threshold.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax
from jax.nn import logsumexp

DEFAULT_THRESHOLD = 1e-6


class SinkhornOutput(NamedTuple):
    """The solved potentials and how the solve went (a pytree, so it leaves jit and vmap).

    The potentials are kept as two parts, `f = row_shift + f_reduced` (likewise g),
    because their sum can be ~C/epsilon larger than what P depends on: for costs
    ~1000 a float32 `f` alone would move P by ~1% when the plan is rebuilt.  Use
    `log_plan` / `transport_plan`, which never add the parts up.  A solver without
    the shift returns zero shifts.
    """

    f_reduced: jax.Array  # (n,) potential of C - row_shift - col_shift; -inf where a == 0
    g_reduced: jax.Array  # (m,) likewise; -inf where b == 0
    row_shift: jax.Array  # (n,)
    col_shift: jax.Array  # (m,)
    iterations: jax.Array  # int32, full (g, f) updates run
    marginal_error: jax.Array  # L1 error of the column marginal after the last update
    converged: jax.Array  # bool, marginal_error <= threshold (DEFAULT_THRESHOLD when none)

    @property
    def f(self) -> jax.Array:
        return self.f_reduced + self.row_shift

    @property
    def g(self) -> jax.Array:
        return self.g_reduced + self.col_shift

    def log_plan(self, cost_matrix: jax.Array, epsilon) -> jax.Array:
        """`log P_ij = (f_i + g_j - C_ij) / epsilon`, -inf on padding."""
        reduced = cost_matrix - self.row_shift[:, None] - self.col_shift[None, :]
        return (self.f_reduced[:, None] + self.g_reduced[None, :] - reduced) / epsilon


def transport_plan(cost_matrix: jax.Array, out: SinkhornOutput, epsilon) -> jax.Array:
    return jnp.exp(out.log_plan(cost_matrix, epsilon))


@dataclasses.dataclass(frozen=True)
class Sinkhorn:
    """Log-domain Sinkhorn run until the column marginal's L1 error is <= `threshold`.

    threshold: stop once the marginal error is at or below it.  `None` disables the
      test: exactly `max_iterations` iterations are run (the reference OTR setting is
      `Sinkhorn(threshold=None, max_iterations=100)`); `converged` is then still
      reported, against `DEFAULT_THRESHOLD`, so a fixed budget never hides a plan that
      is far from feasible.
    max_iterations: the safety cap (or, without a threshold, the exact budget).
    check_every: iterations between two error evaluations (an evaluation costs about
      half an iteration), so the count of a converged solve is rounded up to it.
    patience: stop early after this many evaluations without a new lowest error.  In
      the linear regime Sinkhorn's error falls at every evaluation, so this only fires
      once float32 rounding (~1e-7) has become the floor; the solve then reports
      `converged=False` with the error reached, instead of spinning to the cap.
      `None` turns it off; without a threshold it is off too (a fixed budget is fixed).
    """

    threshold: float | None = DEFAULT_THRESHOLD
    max_iterations: int = 10_000
    check_every: int = 10
    patience: int | None = 50

    def __post_init__(self):
        if self.max_iterations < 1 or self.check_every < 1:
            raise ValueError("max_iterations and check_every must be >= 1")
        if self.patience is not None and self.patience < 1:
            raise ValueError("patience must be >= 1 or None")
        if self.threshold is not None and not self.threshold > 0:
            raise ValueError(f"threshold must be positive or None, got {self.threshold}")

    def __call__(self, cost_matrix: jax.Array, a: jax.Array, b: jax.Array, epsilon) -> SinkhornOutput:
        cost_matrix = jnp.asarray(cost_matrix)
        dtype = cost_matrix.dtype
        epsilon = jnp.asarray(epsilon, dtype)
        log_a = jnp.log(jnp.asarray(a, dtype))
        log_b = jnp.log(jnp.asarray(b, dtype))
        row_on, col_on = jnp.isfinite(log_a), jnp.isfinite(log_b)

        # Shift by row then column minima over the real atoms (padding may hold any cost).
        masked = jnp.where(row_on[:, None] & col_on[None, :], cost_matrix, jnp.inf)
        row_shift = jnp.min(masked, axis=1)
        row_shift = jnp.where(row_on, row_shift, 0.0)
        col_shift = jnp.min(masked - row_shift[:, None], axis=0)
        col_shift = jnp.where(col_on, col_shift, 0.0)
        # Scaled kernel in the log domain: log K_ij = -(C_ij - r_i - s_j) / epsilon.
        log_k = -(cost_matrix - row_shift[:, None] - col_shift[None, :]) / epsilon

        def update_v(u):
            return log_b - logsumexp(u[:, None] + log_k, axis=0)

        def update_u(v):
            return log_a - logsumexp(v[None, :] + log_k, axis=1)

        def error(u, v):
            col = jnp.exp(v + logsumexp(u[:, None] + log_k, axis=0))
            return jnp.sum(jnp.where(col_on, jnp.abs(col - jnp.exp(log_b)), 0.0))

        def iterate(_, uv):
            u, v = uv
            v = update_v(u)
            u = update_u(v)
            # (u - c, v + c) is the same plan and the same trajectory; keeping both near 0
            # keeps float32 resolution (ott's start f = 0 leaves them ~ +-C/epsilon apart).
            c = (jnp.max(u) - jnp.max(v)) / 2
            return u - c, v + c

        def block(state):
            u, v, it, _, best, stale = state
            n = jnp.minimum(self.check_every, self.max_iterations - it)
            u, v = lax.fori_loop(0, n, iterate, (u, v))
            err = error(u, v)
            improved = err < best
            return u, v, it + n, err, jnp.where(improved, err, best), jnp.where(improved, 0, stale + 1)

        def keep_going(state):
            _, _, it, err, _, stale = state
            go = (it < self.max_iterations) & ~jnp.isnan(err)
            if self.threshold is not None:
                go &= ~(err <= self.threshold)
                if self.patience is not None:
                    go &= stale < self.patience
            return go

        # Start from f = 0 (as ott-jax does), so that a fixed budget follows its trajectory.
        u0 = jnp.where(row_on, -row_shift / epsilon, -jnp.inf).astype(dtype)
        v0 = jnp.where(col_on, 0.0, -jnp.inf).astype(dtype)
        inf = jnp.asarray(jnp.inf, dtype)
        state = (u0, v0, jnp.asarray(0, jnp.int32), inf, inf, jnp.asarray(0, jnp.int32))
        u, v, iterations, err, _, _ = lax.while_loop(keep_going, block, state)

        f = jnp.where(row_on, epsilon * u, -jnp.inf)
        g = jnp.where(col_on, epsilon * v, -jnp.inf)
        tolerance = DEFAULT_THRESHOLD if self.threshold is None else self.threshold
        return SinkhornOutput(f, g, row_shift, col_shift, iterations, err, err <= tolerance)
