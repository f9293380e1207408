"""Anderson-accelerated kernel-domain Sinkhorn: the same converged plan, 10-40x fewer passes.

`AndersonSinkhorn` solves exactly the problem of `sinkhorn.Sinkhorn` (balanced
entropic OT at absolute epsilon; f is the exact soft c-transform of g, so the row
marginal is exact and `marginal_error` is the column marginal's L1 error) and
returns the same `SinkhornOutput`, so the labeller takes either.  Two things make it
fast; both were measured on hopper episodes (1000 x 1000, cosine, epsilon 0.01):

* Kernel domain.  An iteration is two matrix-vector products with a stored kernel
  `K = exp((F + G - C) / epsilon)` (`K @ v` and `u @ K`, both streaming rows of the
  one array) instead of two log-sum-exp passes over the cost matrix: ~0.15-0.3 ms
  instead of ~1-2 ms on the project's 2-core CPU.  One `exp` pass over the matrix
  costs as much as ~5 iterations, so the kernel is built once per epoch (below).
* Anderson acceleration (type II, `memory` past steps, the least squares scaled
  and ridge-regularised) of the Sinkhorn map on `h = log v`.  At epsilon = 0.01 that
  map's linearisation has a few eigenvalues within 1e-3 .. 1e-6 of 1 (nearly
  separate groups of states) above a bulk ~0.02-0.04 from 1, which is why plain
  Sinkhorn needs 1000-6500 iterations to an L1 error of 1e-6 there.  The
  extrapolation needs ~45 (1e-4), ~65 (1e-5), ~100-250 (1e-6): about what conjugate
  gradients needs on the linearised problem, so no Krylov method does much better.
  Epsilon scaling (0.16 -> 0.01, warm-started) did not reduce the final stage's
  count, and Newton-CG took more matrix-vector products; neither is used.

Float32 guards.  At epsilon = 0.01 `exp(-C / epsilon)` underflows for C > ~0.87,
so the kernel is built from costs reduced by their row and column minima (every row
and column then holds an entry exp(0) = 1), and once a log scaling leaves
`[-absorb_at, absorb_at]` it is absorbed into the potentials `F, G` and the kernel
is rebuilt (a new *epoch*; Schmitzer's stabilisation).  An entry lost to underflow
then weighs at most exp(2 absorb_at - 87) of its row.  The absorption is an outer
loop around the iterations rather than a `lax.cond`, because under `vmap` a cond
becomes a select that would rebuild every kernel at every iteration.  A step whose
error is non-finite or `restart_factor` times the best so far is undone: the solve
goes back to the best point of the epoch with an empty Anderson memory.

Zero weights mark padding exactly as in `Sinkhorn`: their kernel rows/columns are 0
and their potentials -inf, so a padded problem has the unpadded solution.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax
from jax.nn import logsumexp

from otpipe.labelling.sinkhorn import DEFAULT_THRESHOLD, SinkhornOutput


class _Point(NamedTuple):
    """A point `h = log v` and what one evaluation of it gives."""

    h: jax.Array  # (m,) log column scaling; 0 on padding
    log_u: jax.Array  # (n,) log row scaling that makes the row marginal exact; 0 on padding
    residual: jax.Array  # (m,) log b - log(column marginal): the plain Sinkhorn step from h
    error: jax.Array  # L1 column-marginal error of the plan of h (inf if anything is non-finite)


class _State(NamedTuple):
    cur: _Point
    best: _Point  # lowest error of this epoch
    d_h: jax.Array  # (memory, m) ring buffer of differences of h
    d_r: jax.Array  # (memory, m) ring buffer of differences of the residual
    valid: jax.Array  # (memory,) bool, which ring-buffer rows hold a difference of this run
    slot: jax.Array  # int32, next ring-buffer row
    iterations: jax.Array  # int32, Anderson steps over all epochs
    lowest: jax.Array  # lowest error met in any epoch (an epoch's `best` restarts with it)
    stale: jax.Array  # int32, steps since the error last went below `lowest`
    absorb: jax.Array  # bool, a log scaling left the safe range: start a new epoch
    restart: jax.Array  # bool, a plain step overflowed or the error stalled: restart exactly
    plain_left: jax.Array  # int32, plain Sinkhorn steps still to take before extrapolating again


def _spd_solve(matrix: jax.Array, rhs: jax.Array) -> jax.Array:
    """Gauss-Jordan for a small, well-conditioned SPD system, unrolled.

    For the ~8 x 8 Anderson system this is a handful of fused elementwise ops, where
    `jnp.linalg.solve` is a LAPACK call costing as much as a third of an iteration.
    """
    k = matrix.shape[0]
    aug = jnp.concatenate([matrix, rhs[:, None]], axis=1)
    for i in range(k):
        pivot_row = aug[i] / aug[i, i]
        aug = aug - aug[:, i : i + 1] * pivot_row[None, :]
        aug = aug.at[i].set(pivot_row)
    return aug[:, k]


@dataclasses.dataclass(frozen=True)
class AndersonSinkhorn:
    """Sinkhorn with Anderson acceleration in the kernel domain; `Sinkhorn`'s call and output.

    threshold: stop once the column marginal's L1 error is at or below it.  `None`
      runs exactly `max_iterations` and reports `converged` against
      `DEFAULT_THRESHOLD`.  Measured on hopper episodes (1000 steps, d = 11, the most
      sensitive MuJoCo case: the reward's exponent scales with T / d), the rewards'
      max relative error is ~2-3x the threshold: 1e-4 -> <= 2.7e-4, 1e-5 -> <= 7e-5.
    max_iterations: cap on iterations (each two matrix-vector products).
    check_every: iterations between two convergence tests.  The error comes free
      with every iteration here, so 1 costs nothing; larger values only round the
      count up (kept so that `OTConfig.check_every` means the same for both solvers).
    memory: Anderson history length; 0 gives plain kernel-domain Sinkhorn.
    mixing: Anderson's damping beta (1 = the undamped Sinkhorn step).
    ridge: Tikhonov term of the (unit-diagonal) Anderson normal equations.
    absorb_at: |log scaling| above which the scalings are absorbed into the potentials.
    restart_factor: an error this many times the epoch's best undoes the step.
    stall: after this many steps without a new lowest error (and every as many more)
      the next epoch starts with one exact log-domain Sinkhorn step, which brings back
      kernel entries lost to underflow (and clears a confused Anderson memory).
    patience: stop (not converged) after this many iterations without a new lowest
      error, which means the float32 floor is above the threshold; `None` turns it
      off, and so does `threshold=None` (a fixed budget is fixed).
    """

    threshold: float | None = DEFAULT_THRESHOLD
    max_iterations: int = 2000
    check_every: int = 1
    memory: int = 8
    mixing: float = 1.0
    ridge: float = 1e-6
    absorb_at: float = 30.0
    restart_factor: float = 100.0
    stall: int = 25
    patience: int | None = 200

    def __post_init__(self):
        if self.max_iterations < 1 or self.check_every < 1 or self.memory < 0:
            raise ValueError("max_iterations and check_every must be >= 1, memory >= 0")
        if self.threshold is not None and not self.threshold > 0:
            raise ValueError(f"threshold must be positive or None, got {self.threshold}")
        if self.patience is not None and self.patience < 1:
            raise ValueError("patience must be >= 1 or None")
        if self.stall < 1:
            raise ValueError("stall must be >= 1")
        if not (self.absorb_at > 0 and self.restart_factor > 1 and self.ridge >= 0 and self.mixing > 0):
            raise ValueError("absorb_at, mixing must be > 0, restart_factor > 1, ridge >= 0")

    def __call__(self, cost_matrix: jax.Array, a: jax.Array, b: jax.Array, epsilon) -> SinkhornOutput:
        cost_matrix = jnp.asarray(cost_matrix)
        dtype = cost_matrix.dtype
        epsilon = jnp.asarray(epsilon, dtype)
        a, b = jnp.asarray(a, dtype), jnp.asarray(b, dtype)
        n, m = cost_matrix.shape
        row_on, col_on = a > 0, b > 0
        both_on = row_on[:, None] & col_on[None, :]
        log_a = jnp.log(jnp.where(row_on, a, 1.0))
        log_b = jnp.log(jnp.where(col_on, b, 1.0))
        memory, beta = max(self.memory, 1), self.mixing  # an all-zero buffer is "no memory"

        # Shift by row then column minima over the real atoms (padding may hold any cost).
        masked = jnp.where(both_on, cost_matrix, jnp.inf)
        row_shift = jnp.where(row_on, jnp.min(masked, axis=1), 0.0)
        col_shift = jnp.where(col_on, jnp.min(masked - row_shift[:, None], axis=0), 0.0)

        def build_kernel(row_shift, col_shift):
            reduced = cost_matrix - row_shift[:, None] - col_shift[None, :]
            return jnp.where(both_on, jnp.exp(-reduced / epsilon), 0.0)

        def evaluate(kernel, h) -> _Point:
            v = jnp.where(col_on, jnp.exp(h), 0.0)
            kv = kernel @ v
            log_u = jnp.where(row_on, log_a - jnp.log(kv), 0.0)
            column = v * (jnp.where(row_on, a / kv, 0.0) @ kernel)
            residual = jnp.where(col_on, log_b - jnp.log(column), 0.0)
            error = jnp.sum(jnp.where(col_on, jnp.abs(column - b), 0.0))
            # One reduction checks both vectors: a NaN or inf anywhere makes the sum non-finite.
            finite = jnp.isfinite(error + jnp.sum(jnp.abs(residual)) + jnp.sum(jnp.abs(log_u)))
            return _Point(h, log_u, residual, jnp.where(finite, error, jnp.inf))

        def needs_absorb(p: _Point):
            return ~(jnp.maximum(jnp.max(jnp.abs(p.h)), jnp.max(jnp.abs(p.log_u))) <= self.absorb_at)

        def step(state: _State, kernel) -> _State:
            cur, best = state.cur, state.best
            plain = ~jnp.any(state.valid)  # an empty memory: this is the plain Sinkhorn step
            if self.memory > 0:
                # gamma = argmin |r - dR gamma|, on unit-scaled columns, ridge-regularised.
                gram = state.d_r @ state.d_r.T
                diag = jnp.diagonal(gram)
                empty = ~(state.valid & (diag > 0))
                inv = jnp.where(empty, 0.0, lax.rsqrt(jnp.where(empty, 1.0, diag)))
                lhs = gram * inv[:, None] * inv[None, :] + jnp.diag(jnp.where(empty, 1.0, self.ridge))
                gamma = _spd_solve(lhs, (state.d_r @ cur.residual) * inv) * inv
                gamma = jnp.where(jnp.isfinite(gamma), gamma, 0.0)
                h = cur.h + beta * cur.residual - gamma @ (state.d_h + beta * state.d_r)
            else:
                h = cur.h + cur.residual
            new = evaluate(kernel, jnp.where(col_on, h, 0.0))

            # An extrapolated step is undone (back to the best point, memory cleared) if its
            # error is non-finite or far above the best; the plain step that follows is kept
            # unless float32 overflows.  Then, or after `stall` steps without a new best (the
            # kernel may lack entries that underflowed), the next epoch restarts exactly.
            finite = jnp.isfinite(new.error)
            reject = ~finite | (~(new.error <= self.restart_factor * best.error) & ~plain)
            improved = new.error < best.error
            # Stagnation counts against the lowest error of all epochs: a restart resets an
            # epoch's best, and must not reset the patience with it.
            stale = jnp.where(new.error < state.lowest, 0, state.stale + 1)
            pick = lambda flag, x, y: jax.tree.map(lambda p, q: jnp.where(flag, p, q), x, y)  # noqa: E731
            cur = pick(reject, best, new)
            # (A rejected step's differences may be non-finite: they are stored as 0, never read.)
            d_h = state.d_h.at[state.slot].set(jnp.where(reject, 0.0, new.h - state.cur.h))
            d_r = state.d_r.at[state.slot].set(jnp.where(reject, 0.0, new.residual - state.cur.residual))
            return _State(
                cur=cur,
                best=pick(improved, new, best),
                d_h=d_h,
                d_r=d_r,
                valid=state.valid.at[state.slot].set(self.memory > 0) & ~reject & (state.plain_left <= 0),
                slot=(state.slot + 1) % memory,
                iterations=state.iterations + 1,
                lowest=jnp.minimum(state.lowest, new.error),
                stale=stale,
                absorb=needs_absorb(cur),
                restart=(~finite & plain) | (stale % self.stall == 0) & (stale > 0),
                plain_left=state.plain_left - 1,
            )

        def going(state: _State):
            go = state.iterations < self.max_iterations
            if self.threshold is not None:
                # Tests after every `check_every` iterations (the count is rounded up to them),
                # never before the first step: like `Sinkhorn`, a solve runs at least one.
                tested = (state.iterations % self.check_every == 0) & (state.iterations > 0)
                go &= ~(tested & (state.cur.error <= self.threshold))
                if self.patience is not None:
                    go &= state.stale < self.patience
            return go

        def exact_step(f, g):
            """One log-domain Sinkhorn step (g, then f) over every entry: no under- or overflow."""
            g = jnp.where(both_on, (f[:, None] - cost_matrix) / epsilon, -jnp.inf)
            g = jnp.where(col_on, epsilon * (log_b - logsumexp(g, axis=0)), 0.0)
            f = jnp.where(both_on, (g[None, :] - cost_matrix) / epsilon, -jnp.inf)
            f = jnp.where(row_on, epsilon * (log_a - logsumexp(f, axis=1)), 0.0)
            return f, g

        def epoch(carry):
            """Move the potentials to the current point, rebuild the kernel, iterate."""
            row_shift, col_shift, state = carry
            f = row_shift + jnp.where(row_on, epsilon * state.cur.log_u, 0.0)
            g = col_shift + jnp.where(col_on, epsilon * state.cur.h, 0.0)
            # Absorbing the scalings is exact; after a float32 failure an exact log-domain step
            # also brings back kernel entries that had underflowed.
            row_shift, col_shift = lax.cond(state.restart, exact_step, lambda f, g: (f, g), f, g)
            kernel = build_kernel(row_shift, col_shift)
            cur = evaluate(kernel, jnp.zeros(m, dtype))
            # An earlier epoch's best point lives in the old base: the new start replaces it.
            # At least one step per epoch, so that epochs cannot repeat without progress.
            # After a restart the next `stall` steps are plain: where the error stalls the
            # scalings usually have to drift (a support that underflowed), which
            # extrapolation only disturbs.
            state = state._replace(
                cur=cur, best=cur, valid=jnp.zeros(memory, bool), absorb=jnp.asarray(False), restart=jnp.asarray(False),
                plain_left=jnp.where(state.restart, self.stall, 0).astype(jnp.int32),
            )  # fmt: skip
            state = lax.while_loop(
                lambda s: going(s) & ~s.absorb & ~s.restart, lambda s: step(s, kernel), state
            )
            return row_shift, col_shift, state

        # The first epoch builds the kernel of the reduced costs (h = log u = 0 absorb nothing).
        zero, no = jnp.zeros((), jnp.int32), jnp.asarray(False)
        start = _Point(jnp.zeros(m, dtype), jnp.zeros(n, dtype), jnp.zeros(m, dtype), jnp.asarray(jnp.inf, dtype))
        empty = jnp.zeros((memory, m), dtype)
        inf = jnp.asarray(jnp.inf, dtype)
        state = _State(start, start, empty, empty, jnp.zeros(memory, bool), zero, zero, inf, zero, ~no, no, zero)
        row_shift, col_shift, state = lax.while_loop(
            lambda carry: going(carry[2]) & (carry[2].absorb | carry[2].restart), epoch, (row_shift, col_shift, state)
        )

        out = state.best  # the lowest error met in the last epoch (the last point when converged)
        f = jnp.where(row_on, epsilon * out.log_u, -jnp.inf)
        g = jnp.where(col_on, epsilon * out.h, -jnp.inf)
        tolerance = DEFAULT_THRESHOLD if self.threshold is None else self.threshold
        return SinkhornOutput(f, g, row_shift, col_shift, state.iterations, out.error, out.error <= tolerance)
