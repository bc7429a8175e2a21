"""Learning a ProMP library and the segmentation together by EM (Lioutikov et al. 2017).

The anchor the paper sets itself against: Lioutikov, Neumann, Maeda and
Peters (2017), "Learning movement primitive libraries through probabilistic
segmentation" (IJRR 36(8)), which learns a library of probabilistic movement
primitives and the segmentation of unlabelled demonstrations jointly by
expectation maximisation over candidate cut points.

The model
---------
A trajectory ``y_{0:T}`` is a sequence of segments. Segment ``i`` picks a
primitive ``k_i`` (the first from ``pi``, the next from row ``k_{i-1}`` of a
transition matrix ``A``: a hidden semi-Markov model; or every one from ``pi``
with ``transitions=False``), a duration ``L_i`` from primitive ``k_i``'s
log-normal, and its ``L_i`` samples from primitive ``k_i``'s ProMP over the
segment's phase ``z = linspace(0, 1, L_i)``, the weights marginalised::

      pi        A           A
      |         |           |
     k_0 -----> k_1 ------> k_2 ---> ...            primitives (Markov chain)
      | \\       | \\         | \\
      |  L_0    |  L_1      |  L_2                 durations  L_i ~ LogNormal(m_k, s_k)
      |  |      |  |        |  |
      v  v      v  v        v  v
     y[0:c_1]  y[c_1:c_2]  y[c_2:c_3]               segments   vec(y) ~ N(Psi_L mu_k,
                                                                Psi_L Sigma_k Psi_L^T + R (x) I)
     c_{i+1} = c_i + L_i, boundaries c_i restricted to candidate cut points

    theta = {pi, A, (m_k, s_k), (mu_k, Sigma_k), R}, with priors:
    Dirichlet(1 + c) on pi and each row of A, an inverse-Wishart-type
    shrinkage of each Sigma_k toward a block-diagonal target, a floor on R.

Inference
---------
* Candidates (:mod:`.candidates`): speed minima under a generous threshold,
  a minimum spacing, a cap per trajectory: a superset of the boundaries.
* Exact E-step over the candidate lattice (:mod:`.lattice`): semi-Markov
  forward-backward, responsibilities of every segment and primitive;
  segment densities from sufficient statistics (:mod:`.scoring`).
* Closed-form MAP M-step (:mod:`.em`): the objective ``log p(X | theta) +
  log p(theta)`` never decreases; a convergence monitor (tolerance,
  iteration cap, history).
* The number of primitives is chosen by the model (:mod:`.search`): an
  over-complete start, removal of unused primitives, and remove / split /
  merge moves accepted by BIC; several restarts and a small grid of basis
  sizes, the best BIC kept.
* Prediction: the Viterbi (MAP) segmentation and its primitives.

The model in Pyro (``engine="pyro"``)
-------------------------------------
* :mod:`.pyro_model`: the HSMM as a Pyro program with priors on every
  parameter (the closed form's), whose duration law (``duration=``:
  ``"lognormal"``, ``"gamma"``, ``"negbinomial"`` or a callable returning a
  torch distribution over lengths) and segment density (``emission=``:
  ``"gaussian"``, or ``"student_t"``, the multivariate Student-t with the
  ProMP marginal covariance as scale matrix, a per-segment scale mixture)
  can be exchanged; also the generative program and a full-covariance
  scoring program for checks.
* :mod:`.torch_lattice`: the segmentation summed out exactly by the
  semi-Markov forward recursion in torch, batched over trajectories on the
  same lattice; segment and boundary posteriors are the gradient of
  ``log Z`` (autograd), equal to the numpy forward-backward's.
* :mod:`.pyro_fit`: MAP by L-BFGS on the log joint read from
  ``poutine.trace``, one code path for any model; ``device="auto"`` runs it
  on a GPU where torch has one. It fits a fixed ``n_primitives`` from the
  same k-means start as the closed form (the BIC search and
  ``init="labels"`` run on the closed form only) and reaches the closed
  form's optimum on the default model (tested); the closed form stays the
  default and the fast path.

Stationary states
-----------------
:mod:`.stationary` (``em_stationary``, :class:`StationaryHSMMSegmenter`) keeps
the semi-Markov chain, the log-normal durations and the exact forward-backward
of :mod:`.lattice` on the regular grid of 0.1 s bins, and replaces the ProMP
emission by a stationary Gaussian per state over the bins' posture and
movement: a model for recordings cut at changes of activity rather than at
the ends of strokes. :mod:`.changepoint` (``em_changepoint``,
:class:`ChangepointHSMMSegmenter`) drops the states: every segment draws a
mean of its own (summed out in closed form), the product-partition model of
Bayesian change-point detection as a one-state semi-Markov model, fitted from
the labelled segments or by EM without labels.

References
----------
Lioutikov, Neumann, Maeda, Peters (2017). Learning movement primitive libraries
through probabilistic segmentation. The International Journal of Robotics
Research 36(8).

Paraschos, Daniel, Peters, Neumann (2013). Probabilistic movement primitives.
NeurIPS.

Schwarz (1978). Estimating the dimension of a model. The Annals of
Statistics 6(2) (the BIC of :mod:`.search`).

Usage::

    from probseg.segmenters.em_hsmm import EMHSMMSegmenter
    seg = EMHSMMSegmenter(seed=0).fit(train)            # unsupervised
    boundaries = seg.predict(test)
    labels = seg.predict_labels(test)                   # "p0", "p1", ...
    library = seg.to_library()                          # for probseg.stitch
    robust = EMHSMMSegmenter(n_primitives=8, engine="pyro", duration="gamma",
                             emission="student_t").fit(train)   # fitted through Pyro
"""

from .changepoint import ChangepointHSMMSegmenter
from .segmenter import EMHSMMSegmenter
from .stationary import StationaryHSMMSegmenter

# saved models name the class by its public path (the registry's), not the submodule
EMHSMMSegmenter.__module__ = __name__

__all__ = ["ChangepointHSMMSegmenter", "EMHSMMSegmenter", "StationaryHSMMSegmenter"]
