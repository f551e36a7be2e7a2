"""`Mpc` against independent truth: a brute-force exact QP solution built here with numpy from
the problem's definition, a KKT certificate checked here on the exported QP, and mpc-core's
own exact reference solver."""

import itertools

import numpy as np
import pytest

import hydraulic_arm_control as hac

H = 0.1
A = np.array([[1.0, H], [0.0, 1.0]])  # double integrator, exact ZOH
B = np.array([[0.5 * H * H], [H]])
Q = np.diag([10.0, 1.0])
P = np.diag([20.0, 2.0])
R = 0.1
S = 0.5
N = 4


def condensed(x0, u_prev, r):
    """The cost 1/2 u'Hu + f'u (+ const) of the problem as mpc-core documents it, states
    eliminated: sum_{k=1}^{N-1} |x_k - r|_Q^2 + |x_N - r|_P^2 + sum_k R u_k^2 + S (u_k - u_{k-1})^2."""
    n, m = 2, 1
    # x_k = A^k x0 + sum_{j<k} A^{k-1-j} B u_j,  k = 1..N
    phi = np.zeros((N * n, N * m))
    free = np.zeros(N * n)
    for k in range(1, N + 1):
        free[(k - 1) * n:k * n] = np.linalg.matrix_power(A, k) @ x0
        for j in range(k):
            phi[(k - 1) * n:k * n, j] = (np.linalg.matrix_power(A, k - 1 - j) @ B)[:, 0]
    weights = np.zeros((N * n, N * n))
    for k in range(1, N + 1):
        weights[(k - 1) * n:k * n, (k - 1) * n:k * n] = P if k == N else Q
    ref = np.tile(r, N)
    hess = 2 * phi.T @ weights @ phi + 2 * R * np.eye(N)
    grad = 2 * phi.T @ weights @ (free - ref)
    # move suppression: D u - e, D the first difference, e = (u_prev, 0, ...)
    d = np.eye(N) - np.eye(N, k=-1)
    e = np.zeros(N)
    e[0] = u_prev[0]
    hess += 2 * S * d.T @ d
    grad += -2 * S * d.T @ e
    return hess, grad


def brute_force(x0, u_prev, r, lo, hi):
    """The exact optimum over the box lo <= u_k <= hi: every active set (free, at lo, at hi per
    stage) tried, the best feasible candidate kept (a convex QP's optimum is among them)."""
    hess, grad = condensed(x0, u_prev, r)
    best, best_cost = None, np.inf
    for pattern in itertools.product((None, lo, hi), repeat=N):
        fixed = [i for i, v in enumerate(pattern) if v is not None]
        free = [i for i, v in enumerate(pattern) if v is None]
        u = np.zeros(N)
        for i in fixed:
            u[i] = pattern[i]
        if free:
            hff = hess[np.ix_(free, free)]
            rhs = -(grad[free] + hess[np.ix_(free, fixed)] @ u[fixed])
            u[free] = np.linalg.solve(hff, rhs)
        if np.all(u >= lo - 1e-12) and np.all(u <= hi + 1e-12):
            cost = 0.5 * u @ hess @ u + grad @ u
            if cost < best_cost:
                best, best_cost = u, cost
    return best


def make(backend="riccati", **extra):
    mpc = hac.Mpc(
        2, 1, N,
        state_weight=np.diag(Q), terminal_weight=np.diag(P),
        input_weight=R, input_rate_weight=S,
        input_lower=[-0.5], input_upper=[0.5],
        backend=backend, **extra,
    )
    mpc.set_model(A, B)
    return mpc


@pytest.mark.parametrize("backend,tol", [("riccati", 1e-5), ("active_set", 1e-9), ("riccati_active_set", 1e-9), ("clarabel", 1e-5)])
@pytest.mark.parametrize("x0,u_prev", [([0.0, 0.0], [0.0]), ([0.3, -0.2], [0.4]), ([-0.1, 0.05], [-0.5])])
def test_solution_is_the_exact_optimum(backend, tol, x0, u_prev):
    r = np.array([1.0, 0.0])
    mpc = make(backend)
    mpc.set_reference(r)
    result = mpc.solve(x0, u_prev)
    truth = brute_force(np.array(x0), np.array(u_prev), r, -0.5, 0.5)
    assert result.status == "solved" and result.solved and result.error is None
    assert result.inputs.shape == (N, 1) and result.states.shape == (N, 2)
    np.testing.assert_allclose(result.inputs[:, 0], truth, atol=tol)
    np.testing.assert_allclose(result.u, truth[:1], atol=tol)
    # the plan's states follow the model from x0
    x = np.array(x0, dtype=float)
    for k in range(N):
        x = A @ x + B @ result.inputs[k]
        np.testing.assert_allclose(result.states[k], x, atol=1e-6)
    assert 0 < result.iterations and result.solve_time > 0


def test_the_box_binds_in_these_cases():
    # the brute force's optimum is on the box for a far reference: the test above tests limits
    truth = brute_force(np.zeros(2), np.zeros(1), np.array([1.0, 0.0]), -0.5, 0.5)
    assert np.isclose(np.abs(truth).max(), 0.5)


def kkt_residual(qp, z):
    """Largest KKT residual of z for min 1/2 z'Pz + q'z s.t. Gz <= h, multipliers of the rows
    active at z found by least squares here (they must be >= 0)."""
    p, q, g, h = qp["P"], qp["q"], qp["G"], qp["h"]
    gap = h - g @ z
    active = gap < 1e-6
    grad = p @ z + q
    if active.any():
        lam, *_ = np.linalg.lstsq(g[active].T, -grad, rcond=None)
        stationarity = np.abs(grad + g[active].T @ lam).max()
        dual = max(0.0, -lam.min())
    else:
        stationarity, dual = np.abs(grad).max(), 0.0
    primal = max(0.0, -gap.min())
    return max(stationarity, dual, primal)


@pytest.mark.parametrize("backend", ["riccati", "active_set", "clarabel"])
def test_state_limits_and_total_limit_meet_kkt_on_the_exported_qp(backend):
    n, m = 2, 2
    a = np.array([[1.0, 0.0], [0.0, 1.0]])
    b = np.array([[0.1, 0.0], [0.0, 0.1]])
    mpc = hac.Mpc(
        n, m, 5, state_weight=[10.0, 10.0], input_weight=0.01, input_rate_weight=0.1,
        state_lower=[-1.0, -1.0], state_upper=[0.25, 0.25],
        input_lower=[-1.0, -1.0], input_upper=[1.0, 1.0], total_input_limit=1.2,
        slack_quadratic=1e3, backend=backend,
    )
    mpc.set_model(a, b)
    mpc.set_reference([1.0, -0.5])
    # x0 above the upper limit 0.25: at most 0.1 back per step, so the first states need slack
    x0, u_prev = np.array([0.6, 0.0]), np.array([0.0, 0.0])
    result = mpc.solve(x0, u_prev)
    assert result.solved, result.error
    total = np.abs(result.inputs).sum(axis=1)
    assert np.all(total <= 1.2 + 1e-7)
    assert total[0] == pytest.approx(1.2, abs=1e-5)  # the total limit binds
    assert result.max_slack > 0.1  # the soft state limit gives
    np.testing.assert_allclose(result.state_slack[0, 0], x0[0] - 0.1 - 0.25, atol=1e-5)
    qp = mpc.export_qp(x0, u_prev)
    scale = qp["variable_scale"]
    z = np.concatenate([result.inputs.ravel(), result.state_slack.ravel()]) / scale
    assert z.shape == qp["q"].shape
    assert kkt_residual(qp, z) < 1e-5
    exact = mpc.reference_solution(x0, u_prev)
    assert exact["kkt_worst"] < 1e-9
    assert kkt_residual(qp, exact["z"]) < 1e-9
    np.testing.assert_allclose(result.inputs, exact["u"], atol=1e-5)


def test_failure_returns_the_admissible_fallback():
    mpc = make("riccati", max_iterations=1, fallback="hold")
    mpc.set_reference([1.0, 0.0])
    result = mpc.solve([0.3, -0.2], [0.4])
    assert not result.solved
    assert result.status == "iteration_limit"
    assert "iteration" in result.error.lower() or "limit" in result.error.lower(), result.error
    np.testing.assert_array_equal(result.u, [0.0])  # hold: zero flow
    assert result.inputs is None and result.states is None
    mpc.set_max_iterations(100)
    assert mpc.solve([0.3, -0.2], [0.4]).solved

    constant = make("riccati", max_iterations=1, fallback=[0.9])
    constant.set_reference([1.0, 0.0])
    # a constant fallback is projected onto the input box
    np.testing.assert_allclose(constant.solve([0.3, -0.2], [0.4]).u, [0.5])
    assert constant.is_admissible_input([0.5]) and not constant.is_admissible_input([0.6])


def test_update_in_place_equals_a_fresh_controller():
    first = make("active_set")
    first.set_reference([1.0, 0.0])
    first.solve([0.0, 0.0], [0.0])
    a2 = np.array([[1.0, H], [0.0, 0.9]])
    first.update(a=a2, b=B, reference=[0.5, 0.0])
    updated = first.solve([0.1, 0.0], [0.1])
    fresh = make("active_set")
    fresh.set_model(a2, B)
    fresh.set_reference([0.5, 0.0])
    expected = fresh.solve([0.1, 0.0], [0.1])
    np.testing.assert_allclose(updated.inputs, expected.inputs, atol=1e-10)


def test_continuous_model_is_discretised_exactly():
    # the double integrator's ZOH is A, B above
    continuous = make("active_set")
    continuous.set_continuous_model([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], H)
    continuous.set_reference([1.0, 0.0])
    discrete = make("active_set")
    discrete.set_reference([1.0, 0.0])
    np.testing.assert_allclose(
        continuous.solve([0.2, 0.1], [0.0]).inputs,
        discrete.solve([0.2, 0.1], [0.0]).inputs,
        atol=1e-10,
    )


def test_reference_trajectory_per_stage():
    mpc = make("active_set")
    trajectory = np.array([[0.1 * k, 0.0] for k in range(1, N + 1)])
    mpc.set_reference(trajectory)
    by_stage = make("active_set")
    for k in range(1, N + 1):
        by_stage.set_reference(trajectory[k - 1], stage=k)
    np.testing.assert_allclose(
        mpc.solve([0.0, 0.0], [0.0]).inputs, by_stage.solve([0.0, 0.0], [0.0]).inputs, atol=1e-12
    )


def test_auto_backend_takes_the_active_set_where_it_applies():
    def build(horizon=5, **slack):
        return hac.Mpc(
            2, 2, horizon, state_weight=[10.0, 10.0], input_weight=0.01,
            state_lower=[-1.0, -1.0], state_upper=[0.25, 0.25],
            input_lower=[-1.0, -1.0], input_upper=[1.0, 1.0], total_input_limit=1.2, **slack,
        )
    assert build(slack_quadratic=1e3).backend == "active_set"
    # beyond 64 inputs over the horizon (2 x 40): the same iteration on the stage-wise problem
    assert build(horizon=40, slack_quadratic=1e3).backend == "riccati_active_set"
    # an exact (linear-only) slack penalty leaves the dual without curvature: the interior point
    assert build(slack_quadratic=0.0, slack_linear=1e2).backend == "riccati"
    assert hac.Mpc(2, 1, 5, backend="riccati").backend == "riccati"
