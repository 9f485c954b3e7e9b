"""The default proposal of the posterior's ensemble sampler: differential evolution, vectorised.

emcee's ``DEMove`` (ter Braak 2006; Nelson et al. 2014) proposes, for each walker of one half of
the ensemble, ``q = x + gamma (x_a - x_b)`` with ``x_a != x_b`` two walkers of the other half and
``gamma = gamma0 (1 + sigma e)``, ``gamma0 = 2.38 / sqrt(2 ndim)``, and accepts it with probability
``min(1, p(q) / p(x))``. Its ``RedBlueMove.propose`` loops over the walkers in Python to draw the
acceptances, and its pair sampling builds every ordered pair: on a small problem (24 walkers,
1439 samples) that Python is about a third of a step (``scripts/bench_posterior.py``).
:class:`DifferentialEvolution` is the same proposal and the same acceptance rule, drawn for the
whole half at once.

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

from typing import Any

import numpy as np

__all__ = ["DifferentialEvolution"]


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
