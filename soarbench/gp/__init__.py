"""Gaussian-process core of the learner: independent of gliders (docs/design.md section 1).

### Public API
- ``SquaredExponential(length_scales (d,), signal_var, periods=None)``: eq. 8 with wrapped
  (periodic) dimensions; ``k(A (n, d), B (m, d)) -> (n, m)``.
- ``ExactGP(kernel, noise_var, box_lo (d,), box_hi (d,), check_every=0, flush_every=128,
  group_dims=None)``: ``.n``, ``.X``, ``.y``, ``.alpha``; ``add(x, y)``; ``update_targets(v)``;
  ``learn(x, y, v)`` (add then move all targets in one pass); ``predict(Xs) -> (mean, var)``;
  ``variance_volume()``; ``information_gain(Xs) -> (m,)``;
  ``joint_information_gain(Xs, set_ids, n_sets) -> (n_sets,)``; ``remove(i, v=None)`` (then
  y += v, K_y^-1 v taken in the deletion's pass);
  ``check(repair=False)``; ``state_dict()`` / ``ExactGP.from_state_dict(d)``;
  ``group_by(dims)`` (K_y^-1 and B grouped by the values of those inputs, the look-ahead's
  commands), ``set_flush_every(k)``, ``tracks_information``.
- ``SparseGP(kernel, noise_var, box_lo, box_hi, budget=1000, beta_tol=None, score="loo")``: the
  same API, ``add(x, y) -> (admitted, removed_index | None)``, ``learn(x, y, v)`` (the same
  return; v (n + 1,) moves the kept points' targets), ``.n_seen``; its ``remove(i)`` takes no v
  (``learn`` moves the targets of a deletion).
- ``fit_hyperparameters(X, y, periods=None, n_starts=5, seed=0) -> (HyperParameters, nlml)``;
  ``fit_pooled([(X, y), ...], ...)`` for several runs' training sets at once.
- ``HyperParameters(length_scales, signal_var, noise_var, periods)`` with ``.kernel()``.
- ``ExactGP.fit(kernel, noise_var, box_lo, box_hi, X, y)``: an O(N^3) batch build.
- ``box_measure``, ``w_cross``: the box integrals (eqs. 9-11), for tests and tools.

### Modules
kernel.py (eq. 8), infogain.py (eqs. 9-11 box integrals, joint gain assembly), exact.py
(incremental exact GP), factored.py (look-ahead gains from per-state products), tables.py (the
k and W tables of a decision in one pass), relayout.py (moving rows and columns with a low-rank
update in one pass), sparse.py (Csato-Opper, section 6.2), hypers.py (NLML fit, section 3.1).
"""

from .exact import ExactGP
from .hypers import HyperParameters, fit_hyperparameters, fit_pooled
from .infogain import box_measure, w_cross
from .kernel import SquaredExponential
from .sparse import SparseGP

__all__ = [
    "ExactGP",
    "HyperParameters",
    "SparseGP",
    "SquaredExponential",
    "box_measure",
    "fit_hyperparameters",
    "fit_pooled",
    "w_cross",
]
