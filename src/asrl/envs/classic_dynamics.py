"""The dynamics of CartPole-v1, MountainCar-v0, Acrobot-v1 and MountainCarContinuous-v0, batched
and compiled with numba: a transcription of Gymnasium 1.x's (same constants, same order of
floating-point operations, float64 state, float32 observations), the built-in potentials of each
(``_<env>_pot``, in [0, 1]) and the kernels that step or reset all rows at once with the time
limit, the shaped rewards and autoreset (``_step_kernel``, ``_reset_kernel``; for
MountainCarContinuous-v0's float actions ``_mcc_step_kernel``, whose ``_mcc_phys`` repeats
Gymnasium's mix of float32 and float64 arithmetic, NumPy 2's promotion rules, operation by
operation, so that the states agree bit for bit). ``classic.ClassicVecEnv`` wraps them;
``tests/envs/test_classic.py`` checks them against Gymnasium step by step. One file on purpose:
numba's disk cache checks only the file a function is defined in, so a kernel cached here would
miss an edit to physics in another file.
"""

from __future__ import annotations

import math

import numpy as np

from asrl.jit import load_numba, numba

load_numba()  # before the first kernel: numba without its scipy BLAS probe (asrl.jit)

njit = numba.njit(cache=True, nogil=True)

# --------------------------------------------------------------------------- CartPole-v1
CP_GRAVITY = 9.8
CP_MASSCART = 1.0
CP_MASSPOLE = 0.1
CP_TOTAL_MASS = CP_MASSPOLE + CP_MASSCART
CP_LENGTH = 0.5
CP_POLEMASS_LENGTH = CP_MASSPOLE * CP_LENGTH
CP_FORCE_MAG = 10.0
CP_TAU = 0.02
CP_THETA_THRESHOLD = 12 * 2 * math.pi / 360
CP_X_THRESHOLD = 2.4


@njit
def _cartpole_phys(s: np.ndarray, a: int) -> tuple[float, bool]:
    # gymnasium/envs/classic_control/cartpole.py, CartPoleEnv.step, Euler integrator.
    x, x_dot, theta, theta_dot = s[0], s[1], s[2], s[3]
    force = CP_FORCE_MAG if a == 1 else -CP_FORCE_MAG
    costheta = math.cos(theta)
    sintheta = math.sin(theta)
    temp = (force + CP_POLEMASS_LENGTH * (theta_dot * theta_dot) * sintheta) / CP_TOTAL_MASS
    thetaacc = (CP_GRAVITY * sintheta - costheta * temp) / (
        CP_LENGTH * (4.0 / 3.0 - CP_MASSPOLE * (costheta * costheta) / CP_TOTAL_MASS)
    )
    xacc = temp - CP_POLEMASS_LENGTH * thetaacc * costheta / CP_TOTAL_MASS
    x = x + CP_TAU * x_dot
    x_dot = x_dot + CP_TAU * xacc
    theta = theta + CP_TAU * theta_dot
    theta_dot = theta_dot + CP_TAU * thetaacc
    s[0], s[1], s[2], s[3] = x, x_dot, theta, theta_dot
    terminated = (
        x < -CP_X_THRESHOLD
        or x > CP_X_THRESHOLD
        or theta < -CP_THETA_THRESHOLD
        or theta > CP_THETA_THRESHOLD
    )
    return 1.0, terminated


@njit
def _cartpole_obs(s: np.ndarray, out: np.ndarray) -> None:
    for j in range(4):
        out[j] = s[j]


@njit
def _cartpole_pot(s: np.ndarray, out: np.ndarray) -> None:
    out[0] = 1.0 - abs(s[0]) / CP_X_THRESHOLD
    out[1] = 1.0 - abs(s[2]) / CP_THETA_THRESHOLD


@njit
def _cartpole_reset(s: np.ndarray, u: np.ndarray) -> None:
    # np_random.uniform(-0.05, 0.05, size=(4,)) = low + (high - low) * random()
    for j in range(4):
        s[j] = -0.05 + (0.05 - -0.05) * u[j]


# --------------------------------------------------------------------------- MountainCar-v0
MC_MIN_POSITION = -1.2
MC_MAX_POSITION = 0.6
MC_MAX_SPEED = 0.07
MC_GOAL_POSITION = 0.5
MC_GOAL_VELOCITY = 0.0
MC_FORCE = 0.001
MC_GRAVITY = 0.0025


@njit
def _mountaincar_phys(s: np.ndarray, a: int) -> tuple[float, bool]:
    # gymnasium/envs/classic_control/mountain_car.py, MountainCarEnv.step
    position, velocity = s[0], s[1]
    velocity = velocity + ((a - 1) * MC_FORCE + math.cos(3 * position) * (-MC_GRAVITY))
    velocity = min(max(velocity, -MC_MAX_SPEED), MC_MAX_SPEED)
    position = position + velocity
    position = min(max(position, MC_MIN_POSITION), MC_MAX_POSITION)
    if position == MC_MIN_POSITION and velocity < 0:
        velocity = 0.0
    s[0], s[1] = position, velocity
    return -1.0, position >= MC_GOAL_POSITION and velocity >= MC_GOAL_VELOCITY


@njit
def _mountaincar_obs(s: np.ndarray, out: np.ndarray) -> None:
    out[0] = s[0]
    out[1] = s[1]


@njit
def _mountaincar_pot(s: np.ndarray, out: np.ndarray) -> None:
    out[0] = (math.sin(3.0 * s[0]) + 1.0) / 2.0
    out[1] = abs(s[1]) / MC_MAX_SPEED
    out[2] = (s[0] - MC_MIN_POSITION) / (MC_MAX_POSITION - MC_MIN_POSITION)


@njit
def _mountaincar_reset(s: np.ndarray, u: np.ndarray) -> None:
    s[0] = -0.6 + (-0.4 - -0.6) * u[0]
    s[1] = 0.0


# --------------------------------------------------------------------------- Acrobot-v1
AC_DT = 0.2
AC_MAX_VEL_1 = 4 * math.pi
AC_MAX_VEL_2 = 9 * math.pi


@njit
def _acrobot_dsdt(y: np.ndarray) -> np.ndarray:
    # gymnasium/envs/classic_control/acrobot.py, AcrobotEnv._dsdt ("book" dynamics), verbatim.
    m1 = 1.0
    m2 = 1.0
    l1 = 1.0
    lc1 = 0.5
    lc2 = 0.5
    I1 = 1.0
    I2 = 1.0
    g = 9.8
    pi = math.pi
    a = y[4]
    theta1 = y[0]
    theta2 = y[1]
    dtheta1 = y[2]
    dtheta2 = y[3]
    # Gymnasium's `x**2` on numpy floats calls libm pow(x, 2.0), which differs from x * x by one
    # ulp for some x. An exponent LLVM cannot see as a constant keeps the pow call (a is finite,
    # so two == 2.0 exactly) and the result bit-identical.
    two = 2.0 + 0.0 * a
    d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * math.cos(theta2)) + I1 + I2
    d2 = m2 * (lc2**2 + l1 * lc2 * math.cos(theta2)) + I2
    phi2 = m2 * lc2 * g * math.cos(theta1 + theta2 - pi / 2.0)
    phi1 = (
        -m2 * l1 * lc2 * math.pow(dtheta2, two) * math.sin(theta2)
        - 2 * m2 * l1 * lc2 * dtheta2 * dtheta1 * math.sin(theta2)
        + (m1 * lc1 + m2 * l1) * g * math.cos(theta1 - pi / 2)
        + phi2
    )
    ddtheta2 = (
        a + d2 / d1 * phi1 - m2 * l1 * lc2 * math.pow(dtheta1, two) * math.sin(theta2) - phi2
    ) / (m2 * lc2**2 + I2 - math.pow(d2, two) / d1)
    ddtheta1 = -(d2 * ddtheta2 + phi1) / d1
    out = np.empty(5)
    out[0] = dtheta1
    out[1] = dtheta2
    out[2] = ddtheta1
    out[3] = ddtheta2
    out[4] = 0.0
    return out


@njit
def _wrap(x: float, m: float, big_m: float) -> float:
    diff = big_m - m
    while x > big_m:
        x = x - diff
    while x < m:
        x = x + diff
    return x


@njit
def _acrobot_phys(s: np.ndarray, a: int) -> tuple[float, bool]:
    # AcrobotEnv.step with rk4(_dsdt, s_augmented, [0, dt]); torque from AVAIL_TORQUE.
    torque = -1.0 if a == 0 else (0.0 if a == 1 else 1.0)
    y0 = np.empty(5)
    for j in range(4):
        y0[j] = s[j]
    y0[4] = torque
    dt = AC_DT - 0
    dt2 = dt / 2.0
    k1 = _acrobot_dsdt(y0)
    k2 = _acrobot_dsdt(y0 + dt2 * k1)
    k3 = _acrobot_dsdt(y0 + dt2 * k2)
    k4 = _acrobot_dsdt(y0 + dt * k3)
    ns = y0 + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    s[0] = _wrap(ns[0], -math.pi, math.pi)
    s[1] = _wrap(ns[1], -math.pi, math.pi)
    s[2] = min(max(ns[2], -AC_MAX_VEL_1), AC_MAX_VEL_1)
    s[3] = min(max(ns[3], -AC_MAX_VEL_2), AC_MAX_VEL_2)
    terminated = -math.cos(s[0]) - math.cos(s[1] + s[0]) > 1.0
    return (0.0 if terminated else -1.0), terminated


@njit
def _acrobot_obs(s: np.ndarray, out: np.ndarray) -> None:
    out[0] = math.cos(s[0])
    out[1] = math.sin(s[0])
    out[2] = math.cos(s[1])
    out[3] = math.sin(s[1])
    out[4] = s[2]
    out[5] = s[3]


@njit
def _acrobot_pot(s: np.ndarray, out: np.ndarray) -> None:
    out[0] = (-math.cos(s[0]) - math.cos(s[1] + s[0]) + 2.0) / 4.0


@njit
def _acrobot_reset(s: np.ndarray, u: np.ndarray) -> None:
    # uniform(-0.1, 0.1, size=(4,)).astype(np.float32): the initial state is float32-rounded.
    for j in range(4):
        s[j] = np.float32(-0.1 + (0.1 - -0.1) * u[j])


# ----------------------------------------------------------------- MountainCarContinuous-v0
MCC_GOAL_POSITION = 0.45
MCC_POWER = 0.0015
F32 = np.float32


@njit
def _mcc_phys(s: np.ndarray, a: np.float32, fresh: bool) -> tuple[float, bool]:
    """gymnasium/envs/classic_control/continuous_mountain_car.py, Continuous_MountainCarEnv.step,
    each operation in Gymnasium's precision: ``fresh`` (the first step after a reset) means the
    state is still float64; afterwards it is float32. Returns (reward, terminated)."""
    p, v = s[0], s[1]
    # force = min(max(action[0], -1.0), 1.0): the float32 action, or a Python float if clipped
    clipped = a < F32(-1.0) or a > F32(1.0)
    f = (-1.0 if a < F32(-1.0) else 1.0) if clipped else 0.0
    # c = 0.0025 * math.cos(3 * position): 3 * a float32 position is float32
    c = 0.0025 * math.cos(3 * p) if fresh else 0.0025 * math.cos(np.float64(F32(3.0) * F32(p)))
    # velocity += force * power - c
    if clipped:  # Python floats throughout; a float32 velocity takes the float32 of the sum
        t = f * MCC_POWER - c
        v = v + t if fresh else np.float64(F32(v) + F32(t))
    else:  # float32 * power is float32, minus a Python float is float32
        t32 = F32(F32(a * F32(MCC_POWER)) - F32(c))
        v = v + np.float64(t32) if fresh else np.float64(F32(v) + t32)
    v32 = not fresh
    if (v > F32(MC_MAX_SPEED)) if v32 else (v > MC_MAX_SPEED):
        v, v32 = MC_MAX_SPEED, False
    if (v < F32(-MC_MAX_SPEED)) if v32 else (v < -MC_MAX_SPEED):
        v, v32 = -MC_MAX_SPEED, False
    # position += velocity: float64 after a reset, else float32 (a Python float becomes float32)
    p = p + v if fresh else np.float64(F32(p) + F32(v))
    p32 = not fresh
    if (p > F32(MC_MAX_POSITION)) if p32 else (p > MC_MAX_POSITION):
        p, p32 = MC_MAX_POSITION, False
    if (p < F32(MC_MIN_POSITION)) if p32 else (p < MC_MIN_POSITION):
        p, p32 = MC_MIN_POSITION, False
    at_wall = (p == F32(MC_MIN_POSITION)) if p32 else (p == MC_MIN_POSITION)
    if at_wall and v < 0:
        v = 0.0
    goal = (p >= F32(MCC_GOAL_POSITION)) if p32 else (p >= MCC_GOAL_POSITION)
    term = goal and v >= 0.0
    a64 = np.float64(a)
    reward = (100.0 if term else 0.0) - a64 * a64 * 0.1
    s[0], s[1] = np.float64(F32(p)), np.float64(F32(v))  # the state is stored as float32
    return reward, term


# One kernel for all envs, dispatching on an integer id, so that numba can cache it on disk
# (closures over jitted functions cannot be cached, and compiling costs ~1.5 s per process).
CARTPOLE, MOUNTAINCAR, ACROBOT, MOUNTAINCAR_CONTINUOUS = 0, 1, 2, 3


@njit
def _phys(env_id: int, s: np.ndarray, a: int) -> tuple[float, bool]:
    if env_id == CARTPOLE:
        return _cartpole_phys(s, a)
    if env_id == MOUNTAINCAR:
        return _mountaincar_phys(s, a)
    return _acrobot_phys(s, a)


@njit
def _obs(env_id: int, s: np.ndarray, out: np.ndarray) -> None:
    if env_id == CARTPOLE:
        _cartpole_obs(s, out)
    elif env_id == MOUNTAINCAR or env_id == MOUNTAINCAR_CONTINUOUS:
        _mountaincar_obs(s, out)
    else:
        _acrobot_obs(s, out)


@njit
def _pot(env_id: int, s: np.ndarray, out: np.ndarray) -> None:
    if env_id == CARTPOLE:
        _cartpole_pot(s, out)
    elif env_id == MOUNTAINCAR or env_id == MOUNTAINCAR_CONTINUOUS:
        _mountaincar_pot(s, out)
    else:
        _acrobot_pot(s, out)


@njit
def _reset(env_id: int, s: np.ndarray, u: np.ndarray) -> None:
    if env_id == CARTPOLE:
        _cartpole_reset(s, u)
    elif env_id == MOUNTAINCAR or env_id == MOUNTAINCAR_CONTINUOUS:
        _mountaincar_reset(s, u)
    else:
        _acrobot_reset(s, u)


@njit
def _after_phys(
    env_id, i, r, term, elapsed, max_steps, noise, phi, scales, gamma, builtin, state, tmp, obs,
    final_obs, rewards, terminated, truncated, ep_ret, ep_len, done_ret, done_len,
):  # fmt: skip
    """Row i after its physics step: time limit, shaping, statistics and autoreset."""
    num_pot = phi.shape[1]
    elapsed[i] += 1
    trunc = elapsed[i] >= max_steps  # Gymnasium's TimeLimit: may coincide with term
    _obs(env_id, state[i], final_obs[i])
    rewards[i, 0] = r
    if builtin:
        _pot(env_id, state[i], tmp)
        for k in range(num_pot):
            nxt = 0.0 if term else scales[k] * tmp[k]
            rewards[i, 1 + k] = r + (gamma * nxt - phi[i, k])
            phi[i, k] = nxt
    ep_ret[i] += r
    ep_len[i] += 1
    terminated[i] = term
    truncated[i] = trunc
    if term or trunc:
        done_ret[i] = ep_ret[i]
        done_len[i] = ep_len[i]
        ep_ret[i] = 0.0
        ep_len[i] = 0
        elapsed[i] = 0
        _reset(env_id, state[i], noise[i])
        _obs(env_id, state[i], obs[i])
        if builtin:
            _pot(env_id, state[i], tmp)
            for k in range(num_pot):
                phi[i, k] = scales[k] * tmp[k]
    else:
        for j in range(obs.shape[1]):
            obs[i, j] = final_obs[i, j]


@njit
def _step_kernel(
    env_id, state, actions, n_actions, elapsed, max_steps, noise, phi, scales, gamma, builtin,
    obs, final_obs, rewards, terminated, truncated, ep_ret, ep_len, done_ret, done_len,
):  # fmt: skip
    """Dynamics, time limit, shaping, autoreset and statistics of every row (discrete actions);
    returns the index of the first invalid action, or -1."""
    tmp = np.empty(max(phi.shape[1], 1))
    for i in range(state.shape[0]):
        a = actions[i]
        if a < 0 or a >= n_actions:
            return i
        r, term = _phys(env_id, state[i], a)
        _after_phys(env_id, i, r, term, elapsed, max_steps, noise, phi, scales, gamma, builtin,
                    state, tmp, obs, final_obs, rewards, terminated, truncated, ep_ret, ep_len,
                    done_ret, done_len)  # fmt: skip
    return -1


@njit
def _mcc_step_kernel(
    state, actions, elapsed, max_steps, noise, phi, scales, gamma, builtin, obs, final_obs,
    rewards, terminated, truncated, ep_ret, ep_len, done_ret, done_len,
):  # fmt: skip
    """``_step_kernel`` for MountainCarContinuous: ``actions`` float32 (N, 1)."""
    tmp = np.empty(max(phi.shape[1], 1))
    for i in range(state.shape[0]):
        r, term = _mcc_phys(state[i], actions[i, 0], elapsed[i] == 0)
        _after_phys(MOUNTAINCAR_CONTINUOUS, i, r, term, elapsed, max_steps, noise, phi, scales,
                    gamma, builtin, state, tmp, obs, final_obs, rewards, terminated, truncated,
                    ep_ret, ep_len, done_ret, done_len)  # fmt: skip


@njit
def _reset_kernel(env_id, state, noise, phi, scales, obs):  # fmt: skip
    num_pot = phi.shape[1]
    tmp = np.empty(max(num_pot, 1))
    for i in range(state.shape[0]):
        _reset(env_id, state[i], noise[i])
        _obs(env_id, state[i], obs[i])
        _pot(env_id, state[i], tmp)
        for k in range(num_pot):
            phi[i, k] = scales[k] * tmp[k]


# ------------------------------------------------------------------- the fused rollout
# A whole rollout of a tanh-MLP policy on these envs in one call (``asrl.kernels.fused``): the
# policy's forward pass, its sampling, the observation statistics, the dynamics and everything
# ``_step_kernel`` does, step after step. It lives here, beside the physics it inlines, because
# numba's disk cache checks only the file a function is defined in.


# ``asrl.kernels.fast_tanh``'s rational tanh (its coefficients and clip, for float32), repeated
# here for the cache's sake as ``_stats_add`` below; ``tests/test_fused_rollout.py`` holds the
# two equal bit for bit. libm's scalar ``tanhf`` took ~27 ns a call in this loop, this ~6 ns:
# 128 of them a step for a 64 x 64 policy, the largest part of a rollout step but the env's.
_T_LIM = np.float32(7.9)
_T_P = (np.float32(0.999999995526954), np.float32(0.1345996671679241),
        np.float32(0.0035902779454204405), np.float32(2.221943665469111e-05),
        np.float32(1.572914987146845e-08))  # fmt: skip
_T_Q = (np.float32(1.0), np.float32(0.46793295751401087), np.float32(0.026234666038785912),
        np.float32(0.00034425115619674115), np.float32(8.715208182144552e-07))  # fmt: skip


@numba.njit(inline="always")
def _tanh32(v):  # fmt: skip
    p0, p1, p2, p3, p4 = _T_P
    q0, q1, q2, q3, q4 = _T_Q
    c = _T_LIM if v > _T_LIM else v  # a NaN passes both tests and stays NaN
    c = -_T_LIM if c < -_T_LIM else c
    y = c * c
    num = (((p4 * y + p3) * y + p2) * y + p1) * y + p0
    den = (((q4 * y + q3) * y + q2) * y + q1) * y + q0
    return c * num / den


@njit
def _mlp_row(x, weights, biases, relu, scratch, out, member=0):  # fmt: skip
    """``out`` = act(... act(x W0 + b0) ...) W_L + b_L for one row ``x`` (float32), ``act``
    tanh (``_tanh32``, the numpy kernels' ``tanh32``) or (``relu``) max(0, .), each product
    summed over its inputs in order, in float32; ``scratch`` (layers, width). Each layer's
    weights are (members, in, out) and its biases (members, out), ``member`` the policy's
    index (an ensemble's; 0 for one policy)."""
    last = len(weights) - 1
    for layer in range(last + 1):
        w = weights[layer][member]
        b = biases[layer][member]
        n_in, n_out = w.shape
        dst = out if layer == last else scratch[layer]
        for j in range(n_out):
            dst[j] = np.float32(0.0)
        for k in range(n_in):
            xk = x[k] if layer == 0 else scratch[layer - 1, k]
            for j in range(n_out):
                dst[j] += xk * w[k, j]
        for j in range(n_out):
            v = dst[j] + b[j]
            if layer < last:
                v = max(v, np.float32(0.0)) if relu else _tanh32(v)
            dst[j] = v


@njit
def _vote_row(x, weights, biases, relu, scratch, out, members, vote, temperature, probs,
              prefs):  # fmt: skip
    """``asrl.votes.behaviour_policy`` of one row, its log written into ``out``: the members'
    logits (``_mlp_row``), each softmax, then the vote (0 linear, 1 majority, 2 rank, the
    order of ``asrl.votes.VOTES``) in float32, as numpy computes it; ``probs`` (members, A)
    and ``prefs`` (A,) scratch. log(max(mu, 1e-30)), as the sampler takes it."""
    n_a = out.shape[0]
    for k in range(members):
        _mlp_row(x, weights, biases, relu, scratch, out, k)
        top = out[0]
        for j in range(1, n_a):
            top = max(top, out[j])
        total = np.float32(0.0)
        for j in range(n_a):
            probs[k, j] = np.exp(out[j] - top)
            total += probs[k, j]
        for j in range(n_a):
            probs[k, j] = probs[k, j] / total
    if vote == 0:
        for j in range(n_a):
            s = probs[0, j]
            for k in range(1, members):
                s += probs[k, j]
            out[j] = s / np.float32(members)
    else:
        for j in range(n_a):
            prefs[j] = 0.0
        for k in range(members):
            for j in range(n_a):
                lower, equal = 0, 0
                for m in range(n_a):
                    lower += probs[k, m] < probs[k, j]
                    equal += probs[k, m] == probs[k, j]
                if vote == 1:  # a share of the vote where j is (one of) the most probable
                    if lower == n_a - equal:
                        prefs[j] += 1.0 / equal
                else:  # Borda points, ties averaged
                    prefs[j] += 1.0 + lower + (equal - 1) / 2.0
        top = np.float32(-np.inf)
        for j in range(n_a):
            out[j] = np.float32(prefs[j]) / np.float32(temperature)
            top = max(top, out[j])
        total = np.float32(0.0)
        for j in range(n_a):
            out[j] = np.exp(out[j] - top)
            total += out[j]
        for j in range(n_a):
            out[j] = out[j] / total
    for j in range(n_a):
        out[j] = np.log(max(out[j], np.float32(1e-30)))


@njit
def _stats_add(x, mean, var, count):  # fmt: skip
    """``asrl.normalize._rms_update`` of a batch (B, D) of float32 rows, in float64: the same
    arithmetic (Chan et al.'s combination), repeated here for the cache's sake (a kernel
    inlined from another file would go stale in numba's cache); ``tests/test_fused_rollout.py``
    holds the two equal bit for bit."""
    b, d = x.shape
    n = count[0]
    total = n + b
    for j in range(d):
        s = 0.0
        for i in range(b):
            s += np.float64(x[i, j])
        b_mean = s / b
        ss = 0.0
        for i in range(b):
            dv = np.float64(x[i, j]) - b_mean
            ss += dv * dv
        b_var = ss / b
        delta = b_mean - mean[j]
        m2 = var[j] * n + b_var * b + delta * delta * (n * b / total)
        mean[j] = mean[j] + delta * (b / total)
        var[j] = m2 / total
    count[0] = total


@njit
def _standardize(x, mean, var, eps, clip, out):  # fmt: skip
    """``asrl.normalize._normalize`` of one row: clip((x - mean) / sqrt(var + eps))."""
    for j in range(x.shape[0]):
        z = (x[j] - mean[j]) / np.sqrt(var[j] + eps)
        out[j] = min(max(z, -clip), clip)


@njit
def _rollout_kernel(
    env_id, continuous, n_actions, state, elapsed, max_steps, reset_noise, phi, scales, gamma,
    builtin, ep_ret, ep_len, weights, biases, relu, std, vote, temperature, act_noise, normalize,
    mean, var, count,
    eps, clip, raw, obs_buf, raw_buf, act_int, act_float, rewards, terminated, truncated,
    final_raw, final_obs, done_ret, done_len,
):  # fmt: skip
    """``T = obs_buf.shape[0]`` steps of all rows from the raw observations ``raw`` (N, D),
    updated in place to the last step's. Per step: each row's policy input (normalised with the
    statistics, frozen, or the raw observation), the policy's outputs (``_mlp_row``; for an
    ensemble, weights of several members, the log of their ``vote``, ``_vote_row``), the
    action (argmax(logits + Gumbel noise), or mean + std * noise for a Gaussian, clipped to
    [-1, 1] for the env), the dynamics and ``_after_phys``; then the statistics take the step's
    new observations (``_stats_add``) and a truncated row's final observation is normalised
    with them. Returns -1, or ``t * N + i`` of a NaN continuous action (nothing of step
    t is applied: the env's state is that after step t - 1)."""
    t_len, n, d = obs_buf.shape
    members = weights[0].shape[0]
    width = 1
    for w in weights:
        width = max(width, w.shape[2])
    scratch = np.empty((len(weights), width), dtype=np.float32)
    out = np.empty(weights[len(weights) - 1].shape[2], dtype=np.float32)
    probs = np.empty((members, out.shape[0]), dtype=np.float32)
    prefs = np.empty(out.shape[0])
    x = np.empty((n, d), dtype=np.float32)
    tmp = np.empty(max(phi.shape[1], 1))
    if normalize:
        for i in range(n):
            _standardize(raw[i], mean, var, eps, clip, x[i])
    else:
        x[:, :] = raw
    for t in range(t_len):
        obs_buf[t] = x
        if normalize:
            raw_buf[t] = raw
        for i in range(n):  # all actions first: the env's rows step after
            if members == 1:
                _mlp_row(x[i], weights, biases, relu, scratch, out)
            else:  # an ensemble: the log of its vote (categorical only)
                _vote_row(x[i], weights, biases, relu, scratch, out, members, vote,
                          temperature, probs, prefs)  # fmt: skip
            if continuous:
                for j in range(out.shape[0]):
                    a = np.float32(np.float64(out[j]) + std[j] * act_noise[t, i, j])
                    if np.isnan(a):  # an infinite one is clipped, as the env would
                        return t * n + i
                    act_float[t, i, j] = a
            else:
                best, arg = -np.inf, 0
                for j in range(out.shape[0]):
                    v = np.float64(out[j]) + act_noise[t, i, j]
                    if v > best:
                        best, arg = v, j
                act_int[t, i] = arg
        for i in range(n):
            if continuous:
                a = min(max(act_float[t, i, 0], np.float32(-1.0)), np.float32(1.0))
                r, term = _mcc_phys(state[i], a, elapsed[i] == 0)
            else:
                r, term = _phys(env_id, state[i], act_int[t, i])
            _after_phys(env_id, i, r, term, elapsed, max_steps, reset_noise[t], phi, scales,
                        gamma, builtin, state, tmp, raw, final_raw[t], rewards[t],
                        terminated[t], truncated[t], ep_ret, ep_len, done_ret[t],
                        done_len[t])  # fmt: skip
        if normalize:
            _stats_add(raw, mean, var, count)
            for i in range(n):
                _standardize(raw[i], mean, var, eps, clip, x[i])
                if truncated[t, i]:
                    _standardize(final_raw[t, i], mean, var, eps, clip, final_obs[t, i])
        else:
            x[:, :] = raw
            for i in range(n):
                if truncated[t, i]:
                    final_obs[t, i] = final_raw[t, i]
    return -1
