"""Coefficient tables of the integrators: data, not code.

RODAS4 (Hairer & Wanner, Solving ODEs II, Sec. IV.7): a 6-stage, L-stable,
stiffly accurate Rosenbrock method of order 4 with an embedded order-3
solution, written for ``(I/(gamma h) - J) K_i = f(U_i) + sum_j C_ij K_j / h``
with ``U_i = y + sum_j A_ij K_j``; the new solution is ``U_6 + K_6`` and the
error estimate is ``K_6``.

DOPRI5 (Dormand & Prince 1980) with Shampine's (1986) quartic continuous
extension ``P``: ``y(theta) = y0 + h sum_i k_i sum_j P_ij theta^(j+1)``.

The tests check both tables against their order conditions.
"""

import numpy as np

RODAS_GAMMA = 0.25
RODAS_A = np.zeros((6, 6))
RODAS_C = np.zeros((6, 6))
RODAS_A[1, 0] = 1.544
RODAS_A[2, :2] = [0.9466785280815826, 0.2557011698983284]
RODAS_A[3, :3] = [3.314825187068521, 2.896124015972201, 0.9986419139977817]
RODAS_A[4, :4] = [1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950]
RODAS_A[5, :5] = [1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950, 1.0]
RODAS_C[1, 0] = -5.6688
RODAS_C[2, :2] = [-2.430093356833875, -0.2063599157091915]
RODAS_C[3, :3] = [-0.1073529058151375, -9.594562251023355, -20.47028614809616]
RODAS_C[4, :4] = [7.496443313967647, -10.24680431464352, -33.99990352819905, 11.70890893206160]
RODAS_C[5, :5] = [
    8.083246795921522,
    -7.981132988064893,
    -31.52159432874371,
    16.31930543123136,
    -6.058818238834054,
]
#: stage times as fractions of the step
RODAS_ALPHA = np.array([0.0, 0.386, 0.21, 0.63, 1.0, 1.0])

DOPRI_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0])
DOPRI_A = np.zeros((7, 7))
DOPRI_A[1, :1] = [1 / 5]
DOPRI_A[2, :2] = [3 / 40, 9 / 40]
DOPRI_A[3, :3] = [44 / 45, -56 / 15, 32 / 9]
DOPRI_A[4, :4] = [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729]
DOPRI_A[5, :5] = [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656]
DOPRI_A[6, :6] = [35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84]
DOPRI_B = DOPRI_A[6].copy()
#: b - b_hat (fifth minus embedded fourth order weights), over the 7 stages
DOPRI_E = np.array([-71 / 57600, 0.0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40])
DOPRI_P = np.array(
    [
        [1.0, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
        [0.0, 0.0, 0.0, 0.0],
        [0.0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799],
        [0.0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072],
        [0.0, 127303824393 / 49829197408, -318862633887 / 49829197408, 701980252875 / 199316789632],
        [0.0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
        [0.0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423],
    ]
)


def _radau_iia():
    """Radau IIA, 3 stages (order 5), built from its collocation nodes.

    ``A[i, j] = integral_0^{c_i} l_j``, with ``l_j`` the Lagrange basis on the
    nodes ``c``; ``P = V^{-1}`` with ``V[i, k] = c_i^(k+1)`` turns the stage
    increments ``Z`` into the collocation polynomial
    ``y(t + theta h) = y + sum_k (P Z)_k theta^(k+1)`` (the dense output).
    The error estimate is Hairer & Wanner's for RADAU5: ``E`` and the real
    eigenvalue ``MU`` of ``A^{-1}``.
    """
    s6 = np.sqrt(6.0)
    c = np.array([(4.0 - s6) / 10.0, (4.0 + s6) / 10.0, 1.0])
    A = np.empty((3, 3))
    for j in range(3):
        others = [c[m] for m in range(3) if m != j]
        lj = np.poly1d(np.poly(others) / np.prod([c[j] - o for o in others]))
        Lj = lj.integ()
        for i in range(3):
            A[i, j] = Lj(c[i]) - Lj(0.0)
    V = np.vander(c, 4, increasing=True)[:, 1:]
    P = np.linalg.inv(V)
    E = np.array([-13.0 - 7.0 * s6, -13.0 + 7.0 * s6, -1.0]) / 3.0
    mu = 3.0 + 3.0 ** (2.0 / 3.0) - 3.0 ** (1.0 / 3.0)
    return A, c, P, E, mu


RADAU_A, RADAU_C, RADAU_P, RADAU_E, RADAU_MU = _radau_iia()


def _radau_transform(A):
    """``T``, ``T^{-1}``, ``alpha``, ``beta`` with ``A^{-1} = T L T^{-1}``.

    ``L = [[mu, 0, 0], [0, alpha, -beta], [0, beta, alpha]]``: the real
    eigenvalue ``mu`` of ``A^{-1}`` and its complex pair ``alpha -+ i beta``
    (Hairer & Wanner IV.8).  The columns of ``T`` are the real eigenvector
    and the real and imaginary parts of the eigenvector of ``alpha - i beta``.
    """
    w, V = np.linalg.eig(np.linalg.inv(A))
    ir = int(np.argmin(np.abs(w.imag)))
    ic = int(np.argmin(w.imag))
    v = V[:, ic]
    T = np.column_stack([V[:, ir].real, v.real, v.imag])
    return T, np.linalg.inv(T), float(w[ic].real), float(-w[ic].imag)


RADAU_T, RADAU_TI, RADAU_ALPHA, RADAU_BETA = _radau_transform(RADAU_A)

#: ROS2 (Verwer, Spee, Blom & Hundsdorfer 1999): a two-stage, L-stable Rosenbrock
#: W-method of order 2 with an embedded first-order solution.
ROS2_GAMMA = 1.0 + 1.0 / np.sqrt(2.0)
