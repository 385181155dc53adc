"""Example 1's closed loop in plain numpy, as an engineer would write it from the paper.

The baseline of ``dosc-ros bench startup``: the script a user writes instead of
``dosc-ros simulate``. It imports nothing of dosc_ros; the gains, plant and reference are
the paper's Example 1 (``docs/algorithm.md``), written in. The sampled-data loop is the
one the suite runs (plant RK4 with the torque held; the dead-zone; the torque released
``tau`` after its command by linear interpolation on the record of D(v), 0 before the
first; the controller's states integrated by RK4 over the sample with ``x_k`` and its
inputs held), with the controller as the paper states it: the full state vector
``mu, omega, rho, phi, W`` (W as an n x N array), the RBF networks as one array over the
steps and the nodes, the backstepping chain i = 1..n as a loop (alpha_{i-1} feeds
omega_i'). Nothing is tuned for speed nor made slow. ``test_startup_bench.py`` checks
that its trajectory is ``simulate``'s.

Run as a script: ``python plain_numpy_loop.py OUT.csv TAU DURATION`` writes the
trajectory (``numpy.savetxt``, the columns of ``trajectory.csv``).
"""

import sys

import numpy as np

# Example 1 (docs/algorithm.md), n = 3.
N_ORDER = 3
DT = 0.001
X0 = np.array([0.5, 0.0, 0.0])
B = 1.0
DEADZONE_M, DEADZONE_BR, DEADZONE_BL = 1.0, 2.0, -2.0
K = np.array([20.0, 30.0, 40.0])
H = np.array([2.0, 4.0, 3.0])
G = np.array([1.0, 1.0])
LAMBDA = np.array([0.01, 0.02, 0.01])
SIGMA = np.array([5.0, 8.0, 15.0])
P = np.array([8.0, 10.0, 15.0])
L = np.array([20.0, 20.0, 50.0])
EPS = np.array([0.015, 0.01])
W0 = 0.1
CENTRES = np.arange(-5.0, 6.0)
WIDTH = 1.0

COLUMNS = (["t"] + [f"x{i}" for i in range(1, 4)] + ["yd", "e", "v", "u"]
           + [f"{stem}{i}" for stem in ("mu", "z", "Dhat", "Dtrue", "Wnorm")
              for i in range(1, 4)])


def f(x):
    """The plant's nonlinearities f_1..f_3."""
    x1, x2, x3 = x
    return np.array([-x1 - np.sin(x1),
                     x1 ** 2 + x1 * x2 + x2 * np.cos(x1),
                     0.1 * x1 * x2 * np.exp(-x3) + 0.5 * x3 * np.cos(x1 * x2)])


def d(t):
    """The disturbances d_1..d_3."""
    return np.array([0.5 * np.cos(t), np.sin(0.5 * t), np.sin(0.2 * t) + 0.5 * np.cos(0.1 * t)])


def plant_rates(t, x, u):
    return f(x) + np.append(x[1:], B * u) + d(t)


def deadzone(v):
    if v >= DEADZONE_BR:
        return DEADZONE_M * (v - DEADZONE_BR)
    if v <= DEADZONE_BL:
        return DEADZONE_M * (v - DEADZONE_BL)
    return 0.0


def reference(t):
    """y_d and its derivative."""
    return (0.5 * np.sin(t) + 0.5 * np.cos(0.5 * t),
            0.5 * np.cos(t) - 0.25 * np.sin(0.5 * t))


def rbf(x):
    """Phi_i(x_1..x_i) for i = 1..n: shape (n, N)."""
    squares = (x[:, None] - CENTRES[None, :]) ** 2
    return np.exp(-np.cumsum(squares, axis=0) / WIDTH ** 2)


def rk4(rates, t, y, h):
    k1 = rates(t, y)
    k2 = rates(t + h / 2, y + h / 2 * k1)
    k3 = rates(t + h / 2, y + h / 2 * k2)
    k4 = rates(t + h, y + h * k3)
    return y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def unpack(s):
    """mu, omega (omega[0] unused), rho, phi and W of the controller's state vector."""
    n = N_ORDER
    return s[:n], s[n:2 * n], s[2 * n:3 * n], s[3 * n:4 * n], s[4 * n:].reshape(n, -1)


def surfaces(x, yd, yd_dot, mu, omega, rho, phi, W, phi_x):
    """z, d_hat, alpha (alpha_n = m v) and the filters' rates (od[0] = yd_dot), in order
    i = 1..n."""
    n = N_ORDER
    z, od, alpha = np.zeros(n), np.zeros(n), np.zeros(n)
    d_hat = np.zeros(n)
    w_phi = np.sum(W * phi_x, axis=1)
    for i in range(n):
        if i == 0:
            z[0] = x[0] - yd - mu[0]
            od[0] = yd_dot
            coupling = 0.0
        else:
            z[i] = x[i] - omega[i] - mu[i]
            od[i] = (alpha[i - 1] - omega[i]) / EPS[i - 1]
            coupling = -z[i - 1] - G[i - 1] * mu[i - 1]
        d_hat[i] = L[i] * (z[i] - rho[i] - phi[i])
        alpha[i] = coupling - K[i] * z[i] - w_phi[i] - d_hat[i] - H[i] * mu[i] + od[i]
    return z, d_hat, alpha, od


def controller_rates(s, x, yd, yd_dot, v, mismatch, phi_x):
    """d/dt of the controller's state with x, y_d, v and D(v(t - tau)) - D(v(t)) held."""
    mu, omega, rho, phi, W = unpack(s)
    z, d_hat, _, od = surfaces(x, yd, yd_dot, mu, omega, rho, phi, W, phi_x)
    gamma = z - rho
    mu_next = np.append(mu[1:], 0.0)
    g_mu_prev = np.append(0.0, G * mu[:-1])
    x_next = np.append(x[1:], DEADZONE_M * v)
    dmu = mu_next - H * mu - g_mu_prev
    dmu[-1] += mismatch
    domega = np.append(0.0, od[1:])
    drho = P * gamma + x_next - od - mu_next + H * mu + g_mu_prev
    dphi = -P * gamma + d_hat
    dW = LAMBDA[:, None] * z[:, None] * phi_x - SIGMA[:, None] * W
    return np.concatenate([dmu, domega, drho, dphi, dW.ravel()])


def simulate(tau, duration, dt=DT):
    """The rows of the trajectory (the columns :data:`COLUMNS`) of ``duration`` s."""
    n, steps = N_ORDER, max(1, int(round(duration / dt)))
    rows = np.empty((steps, len(COLUMNS)))
    times = np.arange(steps) * dt
    applied = np.zeros(steps)           # the delay buffer: D(v_k) at t_k
    x = X0.copy()
    s = np.concatenate([np.zeros(4 * n), np.full(n * CENTRES.size, W0)])
    for k in range(steps):
        t = times[k]
        yd, yd_dot = reference(t)
        phi_x = rbf(x)
        mu, omega, rho, phi, W = unpack(s)
        if k == 0:                      # gamma(0) = 0: rho(0) = z(0)
            rho[:] = surfaces(x, yd, yd_dot, mu, omega, rho, phi, W, phi_x)[0]
        z, d_hat, alpha, _ = surfaces(x, yd, yd_dot, mu, omega, rho, phi, W, phi_x)
        v = alpha[-1] / DEADZONE_M
        applied[k] = deadzone(v)
        u = np.interp(t - tau, times[:k + 1], applied[:k + 1], left=0.0)
        truth = f(x) + d(t)
        truth[-1] += applied[k] - DEADZONE_M * v
        rows[k] = [t, *x, yd, x[0] - yd, v, u, *mu, *z, *d_hat, *truth,
                   *np.linalg.norm(W, axis=1)]
        s = rk4(lambda _, y: controller_rates(y, x, yd, yd_dot, v, u - applied[k], phi_x),
                t, s, dt)
        x = rk4(lambda time, y: plant_rates(time, y, u), t, x, dt)
    return rows


def main(argv):
    path, tau, duration = argv[0], float(argv[1]), float(argv[2])
    np.savetxt(path, simulate(tau, duration), delimiter=",", header=",".join(COLUMNS),
               comments="")


if __name__ == "__main__":
    main(sys.argv[1:])
