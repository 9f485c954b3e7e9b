"""The default proposal of the posterior's ensemble sampler: differential evolution, vectorised.

emcee's ``DEMove`` (ter Braak 2006; Nelson et al. 2014) proposes, for each walker of one half of
the ensemble, ``q = x + gamma (x_a - x_b)`` with ``x_a != x_b`` two walkers of the other half and
``gamma = gamma0 (1 + sigma e)``, ``gamma0 = 2.38 / sqrt(2 ndim)``, and accepts it with probability
``min(1, p(q) / p(x))``. Its ``RedBlueMove.propose`` loops over the walkers in Python to draw the
acceptances, and its pair sampling builds every ordered pair: on a small problem (24 walkers,
1439 samples) that Python is about a third of a step (``scripts/bench_posterior.py``).
:class:`DifferentialEvolution` is the same proposal and the same acceptance rule, drawn for the
whole half at once. :class:`FusedDifferentialEvolution` is the same move again with the proposal,
the log-probability of the proposals and the acceptance of both halves in one jitted call per step:
emcee drives the chain, its backend stores every step, and the Python between the calls of the
log-probability is gone.

References
----------
- ter Braak, C. J. F. 2006. "A Markov Chain Monte Carlo version of the genetic algorithm
  Differential Evolution: easy Bayesian computing for real parameter spaces". Statistics and
  Computing 16(3), 239-249.
- Nelson, B., Ford, E. B. & Payne, M. J. 2014. "RUN DMC: An efficient, parallel code for analyzing
  radial velocity observations using N-body integrations and differential evolution Markov chain
  Monte Carlo". ApJS 210(1), 11.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["DifferentialEvolution", "FusedDifferentialEvolution"]


def _de_move_base() -> type:
    from emcee.moves import DEMove

    return DEMove


class DifferentialEvolution(_de_move_base()):
    """emcee's ``DEMove``, with the proposal and the acceptance drawn for a half-ensemble at once."""

    def get_proposal(self, s: np.ndarray, c: list[np.ndarray], random: Any) -> tuple[np.ndarray, np.ndarray]:
        c = np.concatenate(c, axis=0)
        ns, nc = s.shape[0], c.shape[0]
        # an ordered pair of distinct walkers of the other half, uniformly: a, then b among the rest
        a = random.randint(nc, size=ns)
        b = random.randint(nc - 1, size=ns)
        b = b + (b >= a)
        gamma = self.g0 * (1.0 + self.sigma * random.randn(ns, 1))
        return s + gamma * (c[b] - c[a]), np.zeros(ns)

    def propose(self, model: Any, state: Any) -> tuple[Any, np.ndarray]:
        from emcee.state import State

        nwalkers, _ = state.coords.shape
        self.setup(state.coords)
        accepted = np.zeros(nwalkers, dtype=bool)
        inds = np.arange(nwalkers) % self.nsplits
        if self.randomize_split:
            model.random.shuffle(inds)
        for split in range(self.nsplits):
            mine = inds == split
            others = [state.coords[inds == j] for j in range(self.nsplits) if j != split]
            q, factors = self.get_proposal(state.coords[mine], others, model.random)
            new_log_probs, new_blobs = model.compute_log_prob_fn(q)
            log_ratio = factors + new_log_probs - state.log_prob[mine]
            accepted[mine] = log_ratio > np.log(model.random.rand(int(mine.sum())))
            state = self.update(state, State(q, log_prob=new_log_probs, blobs=new_blobs), accepted, mine)
        return state, accepted


@functools.lru_cache(maxsize=32)
def _fused_step(log_prob: Callable[[jax.Array, Any], jax.Array]) -> Any:
    """The jitted step ``(x (W, D), lp (W,), seed, g0, sigma, data) -> (x, lp, accepted, n_nan)``.

    Cached on ``log_prob`` (the likelihood's own functions are cached per layout, so posteriors
    of one layout share this compilation; jit then caches per shape).
    """
    from brdf_fit._compiler import JitWithFallback
    from brdf_fit.uncertainty._likelihood import LOG_PROB_COMPILER_OPTIONS

    def step(x: jax.Array, lp: jax.Array, seed: jax.Array, g0: jax.Array, sigma: jax.Array, data: Any):
        nwalkers = x.shape[0]
        k_split, *k_halves = jax.random.split(jax.random.PRNGKey(seed), 3)
        # emcee's randomize_split: walkers dealt into two halves (sizes ceil, floor) at random
        perm = jax.random.permutation(k_split, nwalkers)
        halves = (perm[: (nwalkers + 1) // 2], perm[(nwalkers + 1) // 2 :])
        accepted = jnp.zeros(nwalkers, bool)
        n_nan = jnp.zeros((), jnp.int32)
        for split in (0, 1):  # in order: the second half sees the first half's new positions
            mine, other = halves[split], halves[1 - split]
            ka, kb, kg, ku = jax.random.split(k_halves[split], 4)
            ns, nc = mine.shape[0], other.shape[0]
            a = jax.random.randint(ka, (ns,), 0, nc)
            b = jax.random.randint(kb, (ns,), 0, nc - 1)
            b = b + (b >= a)  # an ordered pair of distinct walkers of the other half
            gamma = g0 * (1.0 + sigma * jax.random.normal(kg, (ns, 1), x.dtype))
            xs, xc = x[mine], x[other]
            q = xs + gamma * (xc[b] - xc[a])
            lq = log_prob(q, data)
            bad = jnp.isnan(lq)
            n_nan = n_nan + jnp.sum(bad)
            lq = jnp.where(bad, -jnp.inf, lq)
            take = lq - lp[mine] > jnp.log(jax.random.uniform(ku, (ns,), x.dtype))
            x = x.at[mine].set(jnp.where(take[:, None], q, xs))
            lp = lp.at[mine].set(jnp.where(take, lq, lp[mine]))
            accepted = accepted.at[mine].set(take)
        return x, lp, accepted, n_nan

    return JitWithFallback(step, LOG_PROB_COMPILER_OPTIONS)


class FusedDifferentialEvolution(_de_move_base()):
    """emcee's ``DEMove`` for both halves of the ensemble in one jitted call per step.

    Parameters
    ----------
    log_prob : callable
        ``log_prob(u (K, D), data) -> (K,)``, traceable by JAX (NaN counts as -inf and is counted).
    data : pytree
        Its second argument.
    counter : object, optional
        An object with ``n_calls``, ``n_evaluations`` and ``nan_count`` (the
        :class:`~brdf_fit.uncertainty.LogPosterior`), advanced as its ``__call__`` would be.
    sigma, gamma0 : float
        As for ``DEMove`` (``gamma0`` default ``2.38 / sqrt(2 ndim)``).

    The random numbers of a step are drawn from a JAX key seeded from emcee's generator, so a
    chain is reproducible from emcee's random state, and a resumed chain continues from the state
    stored after its last step.
    """

    def __init__(
        self,
        log_prob: Callable[[jax.Array, Any], jax.Array],
        data: Any,
        *,
        counter: Any = None,
        sigma: float = 1.0e-5,
        gamma0: float | None = None,
    ) -> None:
        super().__init__(sigma=sigma, gamma0=gamma0)
        self._step = _fused_step(log_prob)
        self.data = data
        self.counter = counter

    def propose(self, model: Any, state: Any) -> tuple[Any, np.ndarray]:
        from emcee.state import State

        nwalkers = state.coords.shape[0]
        self.setup(state.coords)
        seed = np.uint32(model.random.randint(0, 2**31 - 1))
        x, lp, accepted, n_nan = self._step(
            state.coords, state.log_prob, seed, np.float64(self.g0), np.float64(self.sigma), self.data
        )
        if self.counter is not None:
            self.counter.n_calls += 2
            self.counter.n_evaluations += nwalkers
            self.counter.nan_count += int(n_nan)
        return State(np.asarray(x), log_prob=np.asarray(lp), blobs=state.blobs), np.asarray(accepted)
