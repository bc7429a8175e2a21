"""Phase-based probabilistic movement primitives (ProMPs).

A ProMP is a Gaussian distribution over the weights ``w`` of a linear basis
function model of a trajectory. With a phase ``z`` in ``[0, 1]`` that runs
linearly over the movement (the "time invariant" formulation: a demonstration
of any duration maps onto the same phase interval),

.. math::

    y_d(z) = \\phi(z)^T w_d, \\qquad w = [w_1; \\dots; w_D] \\sim \\mathcal N(\\mu_w, \\Sigma_w),

where ``phi(z)`` holds ``K`` normalised radial basis functions. The weights of
one demonstration come from ridge regression
``w = (Psi^T Psi + lambda I)^-1 Psi^T Y``; the Gaussian over weights is fitted
to the weights of many demonstrations.

Conventions
-----------
* The weight vector is DoF-major: ``w[d * K + k]`` is the weight of basis
  function ``k`` of DoF ``d``. ``W = w.reshape(D, K)``.
* A trajectory is ``(T, D)``; its stacked vector form (used by the block basis
  ``Psi``) is DoF-major as well: ``vec(Y) = [Y[:, 0]; Y[:, 1]; ...]``, so that
  ``Psi = kron(I_D, Phi)`` with ``Phi`` of shape ``(T, K)``.
* ``Psi_t`` (the block basis at one phase) has shape ``(D * K, D)``, so that
  ``y_t = Psi_t^T w`` as in the paper.

References
----------
Paraschos, Daniel, Peters, Neumann (2013). Probabilistic movement primitives.
NeurIPS. The conditioning update ``L = Sigma_w Psi_t (Sigma_y* + Psi_t^T
Sigma_w Psi_t)^-1``, ``mu_w_new = mu_w + L (y_t* - Psi_t^T mu_w)``,
``Sigma_w_new = Sigma_w - L Psi_t^T Sigma_w`` is theirs.
"""

from .basis import check_phase, default_width, rbf_basis, safe_cholesky
from .model import EndpointSampler, ProMP, ViaPoint

__all__ = [
    "EndpointSampler",
    "ProMP",
    "ViaPoint",
    "check_phase",
    "default_width",
    "rbf_basis",
    "safe_cholesky",
]
