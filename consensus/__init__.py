"""SNI transfer functions, the gain bound k* of Theorem 1, switching-graph tools, the control
laws (consensus and artificial potential fields) and the closed loop, as pure NumPy functions.

This package knows nothing of scenarios, planners or files: ``sim`` composes it.

Equations of the paper and the functions that compute them (modules of
``leadfollow.consensus``; the follower law uses the negative sign, see ``laws``):

============  ===============================================  ====================================
paper         what                                             function
============  ===============================================  ====================================
eq. (3)       ``dx_i/dt = u_i``                                velocities of
                                                               ``protocol.closed_loop`` (integrated
                                                               by ``leadfollow.sim``)
eq. (4)       ``u_a,i = -k C(s) [sum_j a_ij (x_i - x_j)        ``protocol.consensus_input``; terms
              + a_i0 (x_i - x_0)]``                            ``laws.consensus_error``,
                                                               ``laws.controller_output``,
                                                               ``laws.controller_derivative``
eq. (5)       ``E(s) = [I + L (x) (k/s) C(s)]^-1 R(s)``,       ``gain.closed_loop_matrix``
              the network loop of the error (with the
              grounded Laplacian ``H`` for ``L``)
eq. (6)       ``e_ss = 0``                                     ``gain.analyse``
                                                               (``GainReport.closed_loop_stable``,
                                                               ``GainReport.unpinned``)
eq. (7)       ``u_b``, repulsion between agents                ``laws.pairwise_repulsion``
                                                               (kernel ``laws.pair_repulsion_sum``)
eq. (8)       ``u_c``, repulsion from obstacles                ``laws.obstacle_repulsion``
                                                               (kernel
                                                               ``laws.obstacle_repulsion_sum``)
eq. (9)       ``b_ij = 1`` iff ``|x_i - x_j| <= d_b``          cut-off of
                                                               ``laws.repulsion_magnitude``, in
                                                               ``laws.pairwise_repulsion``
eq. (10)      ``c_ik = 1`` iff obstacle distance ``<= d_c``    cut-off of
                                                               ``laws.repulsion_magnitude``, in
                                                               ``laws.obstacle_repulsion``
eq. (11)      ``u_i = u_a,i + u_b,i + u_c,i``                  ``protocol.follower_law``
eq. (12)      ``u_0 = gamma (u_a,0 + u_c,0)``                  ``protocol.leader_law``
(3), (11),    the whole closed loop on the current graph       ``protocol.closed_loop``
(12)                                                           (``backend="numba"``:
                                                               ``kernels.closed_loop_into``)
Theorem 1     ``0 < k < k* = GM / lambda_max(H)``              ``gain.k_star`` (GM:
                                                               ``gain.gain_margin``; SNI:
                                                               ``sni.sni_test``; ``lambda_max``:
                                                               ``graph.lambda_max``)
============  ===============================================  ====================================

Other modules: ``params`` (``ProtocolParams``, the one validated parameter object of the laws and
the kernels), ``controller`` (C(s) and its realisation), ``polynomials`` (exact rational
polynomial toolkit behind ``sni``, ``gain`` and ``delay``), ``delay`` (delay margins: tau* of
each mode from the crossover polynomial, a guaranteed bound from a bound on lambda_max, the
"neighbors" model), ``graph`` (dense Laplacians), ``neighbors``
(sparse radius graphs, Verlet lists), ``switching`` (arbitrary-switching certificate),
``numerics`` (shared constants, KD-tree options), ``backend`` (NumPy or compiled), ``checks``
(argument validation), ``errors``, ``leader_info`` (a moving leader beyond ``rho``: the
leader-velocity observer, the multi-hop relay and the lag and gain analysis of each mode).
``cbf`` (the decentralised CBF safety filter, one exact QP per follower, compiled) and
``unicycle`` (the look-ahead map of differential-drive followers): building blocks of
issue 19, not yet wired into the step.
"""

__all__: list[str] = []
