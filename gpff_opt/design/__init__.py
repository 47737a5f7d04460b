"""Experiment design: which training positions P to learn θ at (journal version of the paper).

* :class:`SequentialDesign` — greedy sequential design over candidate positions by mutual
  information (Krause, Singh & Guestrin, JMLR 2008), posterior variance, or the variance of the
  feedforward Ψ(r)θ(ρ); batches, hyperparameters refitted every round, a stopping rule on the
  predicted ±2σ of the feedforward; plugs into :func:`gpff_opt.framework.learn_at_positions`.
* :mod:`.criteria` — the criteria on covariance matrices, with rank-one updates.
* :func:`regular_grid`, :func:`random_subset` — fixed designs to compare against.
* :func:`inside_hull` — interpolation vs extrapolation by the convex hull of P.
"""

from .criteria import CRITERIA, GreedyState, observation_covariance
from .fixed import nearest_candidates, random_subset, regular_grid
from .hull import inside_hull
from .sequential import Choice, DesignStep, SequentialDesign

__all__ = ["SequentialDesign", "Choice", "DesignStep", "CRITERIA", "GreedyState", "observation_covariance",
           "regular_grid", "random_subset", "nearest_candidates", "inside_hull"]
