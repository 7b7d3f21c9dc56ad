"""The protocol's parameters: one validated object for the NumPy laws and the compiled loop.

:class:`ProtocolParams` holds the realisation of ``C(s)``, the gains, radii, obstacles, walls and
formation offsets of the closed loop (eqs. 4, 7-12). It is built once per run
(``leadfollow.sim.dynamics.make_params`` from a scenario) and passed as it is to the NumPy laws
(``leadfollow.consensus.protocol``) and, packed into named fields by
``leadfollow.consensus.kernels.rate_constants``, to the compiled kernels. ``C(s)`` is always
python-control's realisation (:class:`~leadfollow.consensus.controller.Controller`).

Examples
--------
>>> p = ProtocolParams.from_transfer_function([1.0], [1.0, 1.0], k=1.0, rho=6.0, d_b=2.0,
...     d_c=2.0, mu_b=0.0, mu_c=80.0, gamma=0.2, leader_gain=1.0)  # mu_b = 0: no u_b
>>> p.nc, p.mu_b
(1, 0.0)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from leadfollow.consensus.cbf import CBFParams
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.numerics import LEADER_INFO, MODELS, SAFETY, SAFETY_UPDATE, Measure
from numpy.typing import ArrayLike, NDArray

__all__ = ["LEADER_INFO", "MODELS", "SAFETY", "SAFETY_UPDATE", "ProtocolParams", "check_parameter"]


Array = NDArray[np.float64]

#: Gains that may be 0 (the term is then off); every other scalar must be positive.
_MAY_BE_ZERO = ("mu_b", "mu_c")


def check_parameter(name: str, v: object, *, zero: bool = False, unit: bool = False) -> float:
    """``v`` as a float, validated as a protocol parameter named ``name``: positive and finite,
    or with ``zero`` finite and ``>= 0`` (a repulsion gain: 0 turns the term off), or with
    ``unit`` in (0, 1). The one validator of :class:`ProtocolParams` and of the NumPy laws.

    Examples
    --------
    >>> check_parameter("mu_b", 0, zero=True)
    0.0
    >>> check_parameter("d_b", 0)
    Traceback (most recent call last):
    ...
    leadfollow.consensus.errors.ConsensusInputError: d_b: got 0; expected a positive finite number
    """
    try:
        f = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        raise ConsensusInputError(name, v, "a number") from None
    if zero and not (np.isfinite(f) and f >= 0):
        raise ConsensusInputError(name, v, "a finite number >= 0 (0 turns the term off)")
    if not zero and not (np.isfinite(f) and f > 0):
        raise ConsensusInputError(name, v, "a positive finite number")
    if unit and not f < 1:
        raise ConsensusInputError(name, v, "a number in (0, 1)")
    return f


def _limit(name: str, v: object) -> float:
    """A limit (a speed, a turn rate): a positive number, ``inf`` for none."""
    if isinstance(v, bool) or not isinstance(v, int | float) or not v > 0:
        raise ConsensusInputError(name, v, "a positive number (inf: no limit)")
    return float(v)


def _matrix(name: str, v: ArrayLike, shape: tuple[int, int]) -> Array:
    m = np.ascontiguousarray(np.asarray(v, dtype=np.float64))
    if m.shape != shape or not np.all(np.isfinite(m)):
        raise ConsensusInputError(name, m.shape, f"a finite array of shape {shape}")
    return m


@dataclass(frozen=True, eq=False)
class ProtocolParams:
    """Gains, radii, the realisation of ``C(s)`` and the obstacles of the protocol; validated.

    Attributes
    ----------
    A, B, C, D : ndarray
        State-space realisation of ``C(s)``: ``(nc, nc)``, ``(nc, 1)``, ``(1, nc)``, ``(1, 1)``
        (``nc = 0``, a static gain ``C(s) = D``, is allowed).
    k : float
        Consensus gain (eq. 4; the follower input is ``-k C(s) e``).
    rho : float
        Communication radius (follower-follower and follower-leader).
    d_b, d_c : float
        Repulsion cut-offs between agents (eq. 9) and from obstacles (eq. 10).
    mu_b, mu_c : float
        Repulsion gains (eqs. 7, 8), finite and ``>= 0``; 0 turns that repulsion off.
    gamma : float
        Leader speed factor in (0, 1), eq. (12).
    leader_gain : float
        Proportional gain of the leader towards its waypoint (``u_a,0``).
    centers : ndarray, shape (M, d); radii : ndarray, shape (M,)
        Obstacles (``M = 0`` allowed; ``centers`` is then stored as shape ``(0, 0)``).
    measure : {"surface", "center"}
        Obstacle distance (see ``leadfollow.consensus.laws.obstacle_repulsion``).
    offsets : ndarray, shape (N, d), optional
        Formation offsets ``delta_i``: consensus acts on ``x_i - delta_i`` (module docstring,
        "Formations"). ``None`` (or zeros) is the paper: every follower converges on the
        leader. Checked against the positions at every call.
    leader_repulsion : bool
        Followers are repelled by the leader (eq. 7 with ``j = 0``,
        :func:`leadfollow.consensus.laws.leader_repulsion`); the leader is still not repelled.
        ``False`` (the default here) is the paper-literal law; scenarios turn it on.
    walls : ndarray, shape (2, d), optional
        ``[lower, upper]`` corners of a box whose faces repel the followers like obstacle
        surfaces (eqs. 8, 10 with ``mu_c``, ``d_c``;
        :func:`~leadfollow.consensus.laws.wall_repulsion`); ``None``: no walls. The leader is
        not repelled by them.
    leader_info : {"direct", "observer", "relay"}
        What the followers know of the leader (``LEADER_INFO``; derivations in
        ``leadfollow.consensus.protocol``, "Leader information"). ``"direct"`` (the default)
        is the paper's law; ``"observer"`` adds the estimate ``v_hat`` (a state block) as a
        feed-forward; ``"relay"`` pins every follower holding a relayed packet to its
        estimate ``x0_hat`` and adds the relayed ``u_0``.
    observer_gain : float
        ``gamma_v`` of the observer (positive; read only with ``leader_info = "observer"``).
    delay : float
        Communication delay ``tau >= 0`` (s) of the consensus term (0, the default: none). The
        graph and the repulsion use the current positions; the delayed positions are the
        caller's (a history: ``leadfollow.sim.history``), given to
        :func:`leadfollow.consensus.protocol.closed_loop` as ``delayed``.
    delay_model : {"all", "neighbors"}
        ``"all"``: every position of the consensus error from ``t - tau`` (the follower's own
        and the leader's too); ``"neighbors"``: the follower's own current, its neighbours' and
        the leader's from ``t - tau`` (:func:`leadfollow.consensus.laws.delayed_consensus_error`).
    safety : {"apf", "cbf", "apf+cbf"}
        ``"apf"`` (the default) is the paper: the potential fields ``u_b``, ``u_c`` (and the
        walls') alone. ``"cbf"``: the followers' potential fields are off and every follower's
        velocity passes the decentralised CBF filter (``leadfollow.consensus.cbf``);
        ``"apf+cbf"``: the paper's velocity, then the filter. The leader's own obstacle term
        ``u_c,0`` (eq. 12) is kept in every mode.
    safety_distance : float
        ``D_s``: the centre distance the filter keeps between agents (leader included); an
        agent keeps ``D_s / 2`` from an obstacle's surface and from a wall.
    cbf_alpha : float
        ``alpha`` of the barrier condition ``dh/dt >= -alpha h``.
    cbf_radius : float, optional
        The filter's sensing radius, in ``(safety_distance, rho]`` (``None``: ``rho``).
    max_speed : float
        The filter's speed limit per axis, ``|u_i|_inf <= max_speed`` (``inf``: none).
    cbf_update : {"stage", "step"}
        When the filter is evaluated (``SAFETY_UPDATE``). ``"stage"`` (the default): at every
        stage of the integrator, the filter as a continuous-time law. ``"step"``: once per
        step, at its start, and the filtered velocity held over the step (a zero-order hold,
        as a digital controller applies it); the callers of
        :func:`~leadfollow.consensus.protocol.closed_loop` pass a ``FilterHold``. Under the
        hold every barrier towards followers, obstacles and walls is kept exactly at the
        steps and between them (no integration error: ``leadfollow.consensus.cbf``,
        Guarantees; towards the leader, which moves by RK4 within the step, up to ``|x_i -
        x_0| A_0 dt^2``), and the filter costs one QP per follower and step instead of four
        with RK4. What it does not give: the positions are then integrated to first order (the
        controller states still by the integrator). With Euler both are the same.
    model : {"single", "unicycle"}
        ``"single"`` (the default, the paper): ``dx_i/dt = u_i``. ``"unicycle"`` (2-D only):
        the positions are the look-ahead points ``p_i`` of differential-drive bodies with
        headings ``theta_i``; ``dp_i/dt = s_i u_i``, ``dtheta_i/dt = s_i omega_i``
        (``leadfollow.consensus.unicycle``; ``s_i = 1`` while unsaturated). The filter keeps
        the points ``safety_distance + 2 lookahead`` apart (``cbf_params``), so the bodies,
        each within ``lookahead`` of its point, keep ``safety_distance``.
    lookahead : float
        ``d > 0`` of the look-ahead point (read under ``"unicycle"`` only).
    max_forward_speed, max_turn_rate : float
        The unicycle's limits ``|v| <= max_forward_speed``, ``|omega| <= max_turn_rate``
        (``inf``: none).

    Examples
    --------
    >>> p = ProtocolParams.from_controller(Controller([1.0], [0.01, 0.2, 1.0]), k=1.0, rho=6.0,
    ...     d_b=2.0, d_c=2.0, mu_b=80.0, mu_c=80.0, gamma=0.2, leader_gain=1.0)
    >>> p.nc, p.dim
    (2, None)
    >>> ProtocolParams.from_controller(Controller([1.0], [1.0, 1.0]), k=1.0, rho=6.0, d_b=2.0,
    ...     d_c=2.0, mu_b=80.0, mu_c=80.0, gamma=1.5, leader_gain=1.0)
    Traceback (most recent call last):
    ...
    leadfollow.consensus.errors.ConsensusInputError: gamma: got 1.5; expected a number in (0, 1)
    """

    A: Array
    B: Array
    C: Array
    D: Array
    k: float
    rho: float
    d_b: float
    d_c: float
    mu_b: float
    mu_c: float
    gamma: float
    leader_gain: float
    centers: Array = field(default_factory=lambda: np.empty((0, 0)))
    radii: Array = field(default_factory=lambda: np.empty(0))
    measure: Measure = "surface"
    offsets: Array | None = None
    leader_repulsion: bool = False
    walls: Array | None = None
    leader_info: str = "direct"
    observer_gain: float = 1.0
    delay: float = 0.0
    delay_model: str = "all"
    safety: str = "apf"
    safety_distance: float = 1.0
    cbf_alpha: float = 2.0
    cbf_radius: float | None = None
    max_speed: float = float("inf")
    cbf_update: str = "stage"
    model: str = "single"
    lookahead: float = 0.5
    max_forward_speed: float = float("inf")
    max_turn_rate: float = float("inf")

    def __post_init__(self) -> None:
        a = np.asarray(self.A, dtype=np.float64)
        nc = a.shape[0] if a.ndim == 2 else -1
        set_ = object.__setattr__
        set_(self, "A", _matrix("A", self.A, (nc, nc) if nc >= 0 else (0, 0)))
        set_(self, "B", _matrix("B", self.B, (nc, 1)))
        set_(self, "C", _matrix("C", self.C, (1, nc)))
        set_(self, "D", _matrix("D", self.D, (1, 1)))
        for name in ("k", "rho", "d_b", "d_c", "mu_b", "mu_c", "leader_gain"):
            set_(self, name, check_parameter(name, getattr(self, name), zero=name in _MAY_BE_ZERO))
        set_(self, "gamma", check_parameter("gamma", self.gamma, unit=True))
        c = np.asarray(self.centers, dtype=np.float64)
        r = np.asarray(self.radii, dtype=np.float64)
        if c.size == 0:
            c, r = np.empty((0, 0)), np.empty(0)
        elif c.ndim != 2 or c.shape[1] not in (2, 3):
            raise ConsensusInputError("centers", c.shape, "an (M, 2) or (M, 3) array")
        if r.shape != (c.shape[0],) or np.any(r < 0) or not np.all(np.isfinite(r)):
            raise ConsensusInputError(
                "radii", r.tolist(), f"{c.shape[0]} finite non-negative radii"
            )
        if not np.all(np.isfinite(c)):
            raise ConsensusInputError("centers", "non-finite values", "finite coordinates")
        set_(self, "centers", np.ascontiguousarray(c))
        set_(self, "radii", np.ascontiguousarray(r))
        if self.measure not in ("surface", "center"):
            raise ConsensusInputError("measure", self.measure, "'surface' or 'center'")
        if self.offsets is not None:
            o = np.ascontiguousarray(np.asarray(self.offsets, dtype=np.float64))
            if o.ndim != 2 or o.shape[1] not in (2, 3) or not np.all(np.isfinite(o)):
                raise ConsensusInputError("offsets", o.shape, "a finite (N, 2) or (N, 3) array")
            set_(self, "offsets", o)
        if not isinstance(self.leader_repulsion, bool | np.bool_):
            raise ConsensusInputError("leader_repulsion", self.leader_repulsion, "True or False")
        set_(self, "leader_repulsion", bool(self.leader_repulsion))
        if self.walls is not None:
            w = np.ascontiguousarray(np.asarray(self.walls, dtype=np.float64))
            if w.ndim != 2 or w.shape[0] != 2 or w.shape[1] not in (2, 3):
                raise ConsensusInputError("walls", w.shape, "a (2, d) array [lower, upper]")
            if not (np.all(np.isfinite(w)) and np.all(w[0] < w[1])):
                raise ConsensusInputError("walls", w.tolist(), "finite corners, lower < upper")
            set_(self, "walls", w)
        if self.leader_info not in LEADER_INFO:
            raise ConsensusInputError(
                "leader_info", self.leader_info, "one of " + ", ".join(map(repr, LEADER_INFO))
            )
        set_(self, "observer_gain", check_parameter("observer_gain", self.observer_gain))
        set_(self, "delay", check_parameter("delay", self.delay, zero=True))
        if self.delay_model not in ("all", "neighbors"):
            raise ConsensusInputError("delay_model", self.delay_model, "'all' or 'neighbors'")
        self._check_model()
        self._check_safety()

    def _check_model(self) -> None:
        """The body model's fields (checked in every mode; read under ``"unicycle"`` only)."""
        set_ = object.__setattr__
        if self.model not in MODELS:
            raise ConsensusInputError("model", self.model, "one of " + ", ".join(map(repr, MODELS)))
        set_(self, "lookahead", check_parameter("lookahead", self.lookahead))
        for name in ("max_forward_speed", "max_turn_rate"):
            set_(self, name, _limit(name, getattr(self, name)))
        if self.model == "unicycle" and self.dim == 3:
            raise ConsensusInputError(
                "model", self.model, "'single' in 3-D (the unicycle is planar)"
            )

    @property
    def unicycle(self) -> bool:
        """The followers are unicycles (``model == "unicycle"``)."""
        return self.model == "unicycle"

    @property
    def nh(self) -> int:
        """Heading state entries per follower: 1 for unicycles, else 0."""
        return 1 if self.unicycle else 0

    @property
    def body_margin(self) -> float:
        """What the filter adds to ``safety_distance`` for the bodies: ``2 lookahead`` for
        unicycles (each body is within ``lookahead`` of its point), else 0."""
        return 2.0 * self.lookahead if self.unicycle else 0.0

    def _check_safety(self) -> None:
        """The safety filter's fields (checked in every mode; read outside ``"apf"`` only)."""
        set_ = object.__setattr__
        if self.safety not in SAFETY:
            raise ConsensusInputError(
                "safety", self.safety, "one of " + ", ".join(map(repr, SAFETY))
            )
        for name in ("safety_distance", "cbf_alpha"):
            set_(self, name, check_parameter(name, getattr(self, name)))
        radius = check_parameter(
            "cbf_radius", self.rho if self.cbf_radius is None else self.cbf_radius
        )
        inner = self.safety_distance + self.body_margin
        if self.safety != "apf" and not inner < radius <= self.rho:
            what = "safety_distance" + (" + 2 lookahead" if self.body_margin else "")
            raise ConsensusInputError(
                "cbf_radius", radius, f"a radius in ({what} = {inner:g}, rho = {self.rho:g}]"
            )
        set_(self, "cbf_radius", radius)
        set_(self, "max_speed", _limit("max_speed", self.max_speed))
        if self.cbf_update not in SAFETY_UPDATE:
            raise ConsensusInputError(
                "cbf_update", self.cbf_update, "one of " + ", ".join(map(repr, SAFETY_UPDATE))
            )

    def offsets_t(self, n: int, d: int) -> Array:
        """The offsets axis-major ``(d, N)`` (zeros without a formation), checked against N, d."""
        if self.offsets is None:
            return np.zeros((d, n))
        if self.offsets.shape != (n, d):
            raise ConsensusInputError(
                "offsets", self.offsets.shape, f"one {d}-D offset per follower: shape ({n}, {d})"
            )
        return np.ascontiguousarray(self.offsets.T)

    @property
    def filtered(self) -> bool:
        """The CBF filter is on (``safety`` is ``"cbf"`` or ``"apf+cbf"``)."""
        return self.safety != "apf"

    @property
    def filter_held(self) -> bool:
        """The CBF filter is on and held over each step (``cbf_update == "step"``)."""
        return self.filtered and self.cbf_update == "step"

    @property
    def follower_apf(self) -> bool:
        """The followers' potential fields are on (``safety`` is ``"apf"`` or ``"apf+cbf"``)."""
        return self.safety != "cbf"

    def cbf_params(self) -> CBFParams:
        """The filter's settings (``leadfollow.consensus.cbf.CBFParams``).

        Examples
        --------
        >>> p = ProtocolParams.from_transfer_function([1.0], [1.0, 1.0], k=1.0, rho=6.0,
        ...     d_b=2.0, d_c=2.0, mu_b=80.0, mu_c=80.0, gamma=0.2, leader_gain=1.0,
        ...     safety="cbf", safety_distance=1.0)
        >>> p.cbf_params().pack().tolist()
        [1.0, 2.0, 6.0, inf, 1000000.0, 0.0]
        """
        radius = self.rho if self.cbf_radius is None else self.cbf_radius
        distance = self.safety_distance + self.body_margin
        return CBFParams(distance, self.cbf_alpha, radius, self.max_speed)

    @property
    def nl(self) -> int:
        """Leader-information state blocks per follower and axis: 0 (direct), 1 (observer's
        ``v_hat``, relay's ``x0_hat``)."""
        return 0 if self.leader_info == "direct" else 1

    @property
    def nc(self) -> int:
        """Order of the controller realisation."""
        return self.A.shape[0]

    @property
    def dim(self) -> int | None:
        """Dimension fixed by the obstacles, or ``None`` without obstacles."""
        return self.centers.shape[1] if len(self.centers) else None

    @classmethod
    def from_controller(cls, controller: Controller, **gains: Any) -> ProtocolParams:
        """Take ``(A, B, C, D)`` from a :class:`~leadfollow.consensus.controller.Controller`."""
        return cls(A=controller.A, B=controller.B, C=controller.C, D=controller.D, **gains)

    @classmethod
    def from_transfer_function(cls, num: ArrayLike, den: ArrayLike, **gains: Any) -> ProtocolParams:
        """Realise ``C(s) = num(s)/den(s)`` (highest power first) as the runs do
        (:meth:`Controller.from_coefficients`, python-control's ``tf2ss``) and build."""
        return cls.from_controller(Controller.from_coefficients(num, den), **gains)
