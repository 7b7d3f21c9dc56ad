"""The network's closed loop for one frozen graph: its matrix, and its poles mode by mode.

With the grounded Laplacian ``H = U Lambda U^T`` (:mod:`leadfollow.consensus.graph`) the error
dynamics ``s E = -k C(s) H E`` split into one scalar loop per eigenvalue ``lambda_m`` of H,

    1 + k lambda_m C(s)/s = 0   <=>   s d(s) + k lambda_m n(s) = 0,   C(s) = n(s)/d(s),

so the ``N (order + 1)`` closed-loop poles are the roots of N polynomials of degree
``order + 1`` (:func:`modal_poles`). That costs O(N) instead of the O(N^3) of an
eigendecomposition of the ``N (order + 1)``-square matrix :func:`closed_loop_matrix`, which is
kept as the dense reference for small graphs. Both :mod:`leadfollow.consensus.gain` and
:mod:`leadfollow.consensus.switching` build on this module (neither imports the other's
internals).

Examples
--------
>>> poles = modal_poles(([1], [1, 1]), 2.0, [1.0])
>>> sorted(poles[0].round(6).tolist(), key=lambda z: z.imag)
[(-0.5-1.322876j), (-0.5+1.322876j)]
>>> import numpy as np
>>> M = closed_loop_matrix(([1], [1, 1]), [[1.0]], 2.0)
>>> np.allclose(sorted(np.linalg.eigvals(M), key=np.imag), sorted(poles[0], key=np.imag))
True
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import control
import numpy as np
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.graph import adjacency_from_grounded, grounded_laplacian
from numpy.typing import ArrayLike, NDArray

__all__ = ["as_controller", "check_gain_value", "closed_loop_matrix", "modal_poles"]


def as_controller(controller: Any) -> Controller:
    """Accept a :class:`Controller`, a SISO ``control.TransferFunction`` or ``(num, den)``.

    Examples
    --------
    >>> as_controller(([1], [1, 1])).den
    (1.0, 1.0)
    """
    if isinstance(controller, Controller):
        return controller
    if isinstance(controller, control.TransferFunction):
        return Controller.from_tf(controller)
    if isinstance(controller, tuple | list) and len(controller) == 2:
        return Controller.from_coefficients(*controller)
    raise ConsensusInputError(
        "controller", controller, "a Controller, a TransferFunction or (num, den)"
    )


def check_gain_value(k: Any, field: str = "k") -> float:
    """A consensus gain: a positive finite real number (not a bool), as float.

    Examples
    --------
    >>> check_gain_value(2)
    2.0
    >>> check_gain_value(0)
    Traceback (most recent call last):
    ...
    leadfollow.consensus.errors.ConsensusInputError: k: got 0; expected a positive finite gain
    """
    if isinstance(k, bool) or not isinstance(k, numbers.Real) or not (0 < float(k) < math.inf):
        raise ConsensusInputError(field, k, "a positive finite gain")
    return float(k)


def closed_loop_matrix(controller: Any, H: ArrayLike, k: float) -> NDArray[np.float64]:
    """The network's closed loop ``I (x) A_g - k H (x) (B_g C_g)`` for one coordinate.

    ``(A_g, B_g, C_g)`` realise ``G(s) = C(s)/s`` (position integrator + controller state,
    :meth:`~leadfollow.Controller.loop_state_space`); the state stacks ``(x_i - x_0, xi_i)``
    per follower.
    Its eigenvalues are those of ``A_g - k lambda_m B_g C_g`` over the eigenvalues of H, and
    they are the roots of ``s d(s) + k lambda_m n(s)`` (:func:`modal_poles`). Dense: meant for
    small graphs and as a reference.

    Returns
    -------
    ndarray, shape (N (order + 1), N (order + 1))

    Examples
    --------
    >>> M = closed_loop_matrix(([1], [1, 1]), [[1.0]], 2.0)
    >>> M.tolist()
    [[0.0, 1.0], [-2.0, -1.0]]
    """
    c = as_controller(controller)
    kk = check_gain_value(k)
    h = grounded_laplacian(adjacency_from_grounded(H))
    ag, bg, cg = c.loop_state_space()
    n = h.shape[0]
    return np.kron(np.eye(n), ag) - kk * np.kron(h, bg @ cg)


def modal_poles(controller: Any, k: float, lambdas: ArrayLike) -> NDArray[np.complex128]:
    """Closed-loop poles mode by mode: the roots of ``s d(s) + k lambda n(s)`` for each lambda.

    Parameters
    ----------
    controller : Controller, control.TransferFunction or (num, den)
    k : float
        Positive gain.
    lambdas : array_like, shape (m,)
        Eigenvalues of H (non-negative, finite), e.g. all of them for a small graph or the
        extremes ``lambda_min, lambda_max`` of a large one.

    Returns
    -------
    ndarray of complex, shape (m, order + 1)
        Row m holds the ``order + 1`` roots of mode m (companion-matrix eigenvalues, vectorised
        over the modes), unordered within a row.

    Examples
    --------
    >>> p = modal_poles(([1], [1, 2, 1]), 1.0, [0.0, 2.0])
    >>> p.shape, bool(np.isclose(np.abs(p[0]).min(), 0.0))
    ((2, 3), True)
    """
    c = as_controller(controller)
    kk = check_gain_value(k)
    lam = np.atleast_1d(np.asarray(lambdas, dtype=float))
    if lam.ndim != 1 or not np.all(np.isfinite(lam)) or np.any(lam < 0):
        raise ConsensusInputError("lambdas", lam.shape, "a 1-D array of finite eigenvalues >= 0")
    den = np.asarray(c.den, dtype=float)
    num = np.asarray(c.num, dtype=float)
    sd = np.append(den, 0.0)  # s d(s), highest power first
    n_pad = np.zeros_like(sd)
    n_pad[len(sd) - len(num) :] = num
    coeffs = sd[None, :] + (kk * lam)[:, None] * n_pad[None, :]  # (m, order + 2)
    lead = coeffs[:, 0:1]
    deg = coeffs.shape[1] - 1
    comp = np.zeros((lam.size, deg, deg))
    comp[:, 0, :] = -coeffs[:, 1:] / lead
    if deg > 1:
        comp[:, np.arange(1, deg), np.arange(deg - 1)] = 1.0
    return np.linalg.eigvals(comp).astype(np.complex128)
