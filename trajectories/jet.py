"""Truncated Taylor series ("jets"): exact time derivatives by Taylor-mode differentiation.

A :class:`Jet` holds normalised Taylor coefficients ``c[k] = f^(k)(t) / k!`` for
``k = 0..P`` of a quantity at many times at once (``c`` has shape ``(P+1, *shape)``).
Arithmetic on jets is exact polynomial arithmetic truncated at order ``P`` (Griewank &
Walther, *Evaluating Derivatives*, 2nd ed., ch. 13), so every derivative the trajectory
generator reports (``omega_dot``, ``omega_ddot``, ...) is the analytic derivative of its
closed-form motion, to round-off, with no finite differences anywhere.

Recurrences used (``u``, ``v`` input jets, ``k >= 1``):

- product ``w_k = sum_j u_j v_{k-j}``;
- quotient ``q_k = (u_k - sum_{j=1..k} v_j q_{k-j}) / v_0``;
- square root ``s_k = (u_k - sum_{j=1..k-1} s_j s_{k-j}) / (2 s_0)``;
- sine/cosine ``s_k = (1/k) sum_j j u_j c_{k-j}``, ``c_k = -(1/k) sum_j j u_j s_{k-j}``;
- arctangent ``a' = u' / (1 + u^2)`` integrated term by term.

The same recurrences are compiled point-wise (one sample's coefficient vector at a time) in
:mod:`.trajectory`; this class is their vectorised numpy reference.
"""

from __future__ import annotations

from math import factorial

import numpy as np


class Jet:
    """Taylor coefficients ``c`` of shape ``(P+1, *shape)``; element-wise arithmetic."""

    __slots__ = ("c",)
    __array_priority__ = 1000

    def __init__(self, c: np.ndarray):
        self.c = np.asarray(c, dtype=float)

    # construction -------------------------------------------------------------------
    @staticmethod
    def constant(value, order: int, shape: tuple[int, ...] | None = None) -> Jet:
        """A jet with the given value and zero derivatives."""
        value = np.asarray(value, dtype=float)
        if shape is not None:
            value = np.broadcast_to(value, shape)
        c = np.zeros((order + 1,) + value.shape)
        c[0] = value
        return Jet(c)

    @staticmethod
    def from_derivatives(derivs: list[np.ndarray]) -> Jet:
        """Jet from ``[f, f', f'', ...]`` (derivatives, not Taylor coefficients)."""
        return Jet(np.stack([np.asarray(d, dtype=float) / factorial(k) for k, d in enumerate(derivs)]))

    # inspection ---------------------------------------------------------------------
    @property
    def order(self) -> int:
        return self.c.shape[0] - 1

    @property
    def value(self) -> np.ndarray:
        return self.c[0]

    def derivative(self, k: int) -> np.ndarray:
        """The ``k``-th time derivative ``f^(k) = k! c_k``."""
        return self.c[k] * factorial(k)

    def differentiate(self) -> Jet:
        """The jet of ``f'`` (one order less): ``c'_k = (k+1) c_{k+1}``."""
        k = np.arange(1, self.order + 1).reshape((-1,) + (1,) * (self.c.ndim - 1))
        return Jet(self.c[1:] * k)

    def truncate(self, order: int) -> Jet:
        return Jet(self.c[: order + 1])

    def __getitem__(self, idx) -> Jet:
        """Index the value dimensions (not the coefficient axis)."""
        if not isinstance(idx, tuple):
            idx = (idx,)
        return Jet(self.c[(slice(None),) + idx])

    # arithmetic ---------------------------------------------------------------------
    def __add__(self, other):
        if isinstance(other, Jet):
            p = min(self.order, other.order)
            return Jet(self.c[: p + 1] + other.c[: p + 1])
        other = np.asarray(other, dtype=float)
        c = np.zeros((self.c.shape[0],) + np.broadcast_shapes(self.c.shape[1:], other.shape))
        c[:] = self.c
        c[0] += other
        return Jet(c)

    __radd__ = __add__

    def __neg__(self):
        return Jet(-self.c)

    def __sub__(self, other):
        return self + (-other)

    def __rsub__(self, other):
        return (-self) + other

    def __mul__(self, other):
        if not isinstance(other, Jet):
            return Jet(self.c * np.asarray(other, dtype=float))
        p = min(self.order, other.order)
        a, b = self.c, other.c
        out = np.empty((p + 1,) + np.broadcast_shapes(a.shape[1:], b.shape[1:]))
        for k in range(p + 1):
            acc = a[0] * b[k]
            for j in range(1, k + 1):
                acc = acc + a[j] * b[k - j]
            out[k] = acc
        return Jet(out)

    __rmul__ = __mul__

    def __truediv__(self, other):
        if not isinstance(other, Jet):
            return Jet(self.c / np.asarray(other, dtype=float))
        return self * other.reciprocal()

    def __rtruediv__(self, other):
        return self.reciprocal() * other

    def reciprocal(self) -> Jet:
        """``1 / u`` by the quotient recurrence."""
        v = self.c
        q = np.empty_like(v)
        inv0 = 1.0 / v[0]
        q[0] = inv0
        for k in range(1, self.order + 1):
            acc = v[1] * q[k - 1]
            for j in range(2, k + 1):
                acc = acc + v[j] * q[k - j]
            q[k] = -acc * inv0
        return Jet(q)

    def __pow__(self, n: int):
        if n != 2:
            raise NotImplementedError("Jet.__pow__ supports only squaring")
        return self * self


def sin_cos(u: Jet) -> tuple[Jet, Jet]:
    """``(sin u, cos u)`` by the coupled recurrence."""
    p = u.order
    s = np.empty_like(u.c)
    c = np.empty_like(u.c)
    s[0] = np.sin(u.c[0])
    c[0] = np.cos(u.c[0])
    for k in range(1, p + 1):
        acc_s = u.c[1] * c[k - 1]
        acc_c = u.c[1] * s[k - 1]
        for j in range(2, k + 1):
            acc_s = acc_s + j * u.c[j] * c[k - j]
            acc_c = acc_c + j * u.c[j] * s[k - j]
        s[k] = acc_s / k
        c[k] = -acc_c / k
    return Jet(s), Jet(c)


def sqrt(u: Jet) -> Jet:
    """``sqrt(u)`` for ``u_0 > 0``."""
    s = np.empty_like(u.c)
    s[0] = np.sqrt(u.c[0])
    inv = 0.5 / s[0]
    for k in range(1, u.order + 1):
        acc = u.c[k]
        for j in range(1, k):
            acc = acc - s[j] * s[k - j]
        s[k] = acc * inv
    return Jet(s)


def integrate(du: Jet, value0: np.ndarray) -> Jet:
    """The jet of ``u`` from the jet of ``u'`` (one order more) and the value ``u_0``."""
    k = np.arange(1, du.order + 2).reshape((-1,) + (1,) * (du.c.ndim - 1))
    return Jet(np.concatenate([np.asarray(value0, dtype=float)[None] * np.ones_like(du.c[:1]), du.c / k]))


def arctan(u: Jet) -> Jet:
    """``arctan(u)`` via ``a' = u' / (1 + u^2)``."""
    if u.order == 0:
        return Jet(np.arctan(u.c))
    du = u.differentiate()
    da = du / (1.0 + u.truncate(u.order - 1) * u.truncate(u.order - 1))
    return integrate(da, np.arctan(u.c[0]))


def stack(jets: list[Jet], axis: int = -1) -> Jet:
    """Stack jets along a value axis (``axis`` counts value dimensions, not coefficients)."""
    p = min(j.order for j in jets)
    ax = axis if axis < 0 else axis + 1
    return Jet(np.stack([j.c[: p + 1] for j in jets], axis=ax))


def matmul(a: Jet, b: Jet) -> Jet:
    """Product of matrix jets ``(..., 3, 3)`` (or matrix @ vector ``(..., 3)``)."""
    p = min(a.order, b.order)
    vec = b.c.ndim == a.c.ndim - 1
    out = []

    def product(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.einsum("...ij,...j->...i", x, y) if vec else np.matmul(x, y)

    for k in range(p + 1):
        acc = product(a.c[0], b.c[k])
        for j in range(1, k + 1):
            acc = acc + product(a.c[j], b.c[k - j])
        out.append(acc)
    return Jet(np.stack(out))


def transpose(a: Jet) -> Jet:
    """Transpose of a matrix jet."""
    return Jet(np.swapaxes(a.c, -1, -2))
