"""Marginal covariances of a chain-ordered QR Bayes net (keyframes ``X(0) .. X(M)``, then ``S``).

Sequential QR elimination in the order ``X(0), X(1), ..., X(M), S`` leaves the conditionals
``R_i x_i = d_i - S_i [x_{i+1}; s]`` (``x_M`` has the parent ``s`` only, ``s`` none), whitened
to unit noise. Walking them backwards gives every marginal from the triangular factors (the
square-root form, no normal equations; Kaess et al., "iSAM2", IJRR 2012, section on marginal
covariance recovery; the same recursion as gtsam's Bayes-tree shortcuts):

``Sigma_s = R_s^-1 R_s^-T``; with ``G_i = -R_i^-1 S_i`` and ``P_i`` the joint covariance of the
parents ``(x_{i+1}, s)``: ``Cov(x_i) = R_i^-1 R_i^-T + G_i P_i G_i^T``,
``Cov(x_i, s) = (G_i P_i)[:, s]``. The cost is linear in ``M``.
"""

from __future__ import annotations

import gtsam
import numpy as np


def _blocks(cond: gtsam.GaussianConditional, dims: dict) -> tuple[list, np.ndarray, np.ndarray]:
    keys = list(cond.keys())
    return keys[1:], np.asarray(cond.R()), np.asarray(cond.S()) if len(keys) > 1 else np.zeros((dims[keys[0]], 0))


def chain_marginals(bn: gtsam.GaussianBayesNet, x_keys: list[int], s_key: int | None, dims: dict):
    """``(cov_x (M+1, n_x, n_x), cov_s (n_s, n_s))`` from a Bayes net eliminated in the chain order."""
    n = bn.size()
    n_x = dims[x_keys[0]]
    conds = {bn.at(i).firstFrontalKey(): bn.at(i) for i in range(n)}
    for c in conds.values():
        if len(c.keys()) and c.get_model() is not None and not np.allclose(c.get_model().sigmas(), 1.0):
            raise RuntimeError("chain_marginals expects unit-noise (whitened QR) conditionals")
    out = np.empty((len(x_keys), n_x, n_x))
    if s_key is not None:
        Rs = np.asarray(conds[s_key].R())
        Ri = np.linalg.inv(Rs)
        cov_s = Ri @ Ri.T
        n_s = len(Rs)
    else:
        cov_s, n_s = np.zeros((0, 0)), 0
    # joint covariance of the parents of the next conditional, in the order (x_{i+1}, s)
    joint = cov_s  # of the last conditional's parent: s alone
    for i in reversed(range(len(x_keys))):
        c = conds[x_keys[i]]
        parents, R, S = _blocks(c, dims)
        expect = ([x_keys[i + 1]] if i + 1 < len(x_keys) else []) + ([s_key] if s_key is not None else [])
        if sorted(parents) != sorted(expect):
            raise RuntimeError(
                f"chain_marginals: conditional of key {x_keys[i]} has parents {parents}, expected {expect}"
            )
        Ri = np.linalg.inv(R)
        P = joint
        if parents != expect:  # S's columns follow the conditional's key order: permute (x_{i+1}, s)
            perm = np.concatenate([np.arange(n_x, n_x + n_s), np.arange(n_x)])
            P = P[np.ix_(perm, perm)]
        G = -Ri @ S
        GP = G @ P
        cov_x = Ri @ Ri.T + GP @ G.T
        out[i] = cov_x
        if n_s:
            s_cols = slice(0, n_s) if parents[0] == s_key else slice(len(P) - n_s, len(P))
            cxs = GP[:, s_cols]
            joint = np.block([[cov_x, cxs], [cxs.T, cov_s]])
        else:
            joint = cov_x
    return out, cov_s
