"""The attitude filter against a known motion: it removes a gyro bias, follows the true rotation
and cuts the IMU's orientation noise to the level its crossover predicts."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from rt_core.controller.attitude import AttitudeFilter

H = 0.002
SIGMA_A, SIGMA_G = 2e-3, 5e-3


def _truth(n: int):
    """A torso rocking about x and y and turning about z: rotations and body rates, analytic."""
    t = np.arange(n) * H
    rpy = np.stack([0.05 * np.sin(2 * t), 0.03 * np.sin(3 * t + 1), 0.2 * t], axis=1)
    rpy_rate = np.stack([0.1 * np.cos(2 * t), 0.09 * np.cos(3 * t + 1), 0.2 + 0 * t], axis=1)
    Rs, ws = [], []
    for (r, p, y), (dr, dp, dy) in zip(rpy, rpy_rate):
        R = pin.rpy.rpyToMatrix(r, p, y)
        # body rate of R = Rz(y) Ry(p) Rx(r): omega_body = R^T (dr Rz Ry e_x + dp Rz e_y + dy e_z)
        Rz, Ry = pin.rpy.rpyToMatrix(0, 0, y), pin.rpy.rpyToMatrix(0, p, 0)
        w_world = dr * (Rz @ Ry)[:, 0] + dp * Rz[:, 1] + dy * np.array([0.0, 0.0, 1.0])
        Rs.append(R)
        ws.append(R.T @ w_world)
    return Rs, ws


def _noisy_rotation(R, rng, sigma):
    return R @ pin.exp3(rng.normal(0.0, sigma, 3))


def test_a_gyro_bias_is_estimated_and_the_rotation_followed():
    n = 10_000  # 20 s
    Rs, ws = _truth(n)
    bias = np.array([0.02, -0.015, 0.01])  # rad/s
    f = AttitudeFilter(SIGMA_A, SIGMA_G)
    for R, w in zip(Rs, ws):
        R_est, w_est = f.update(R, w + bias, H)
    assert np.allclose(f.bias, bias, atol=2e-4)
    assert np.linalg.norm(pin.log3(R_est.T @ Rs[-1])) < 1e-4
    assert np.allclose(w_est, ws[-1], atol=3e-4)


def test_the_imu_noise_is_cut_to_what_the_crossover_predicts():
    rng = np.random.default_rng(7)
    n = 15_000
    Rs, ws = _truth(n)
    f = AttitudeFilter(SIGMA_A, SIGMA_G)
    err = []
    for k, (R, w) in enumerate(zip(Rs, ws)):
        R_est, _ = f.update(_noisy_rotation(R, rng, SIGMA_A), w + rng.normal(0, SIGMA_G, 3), H)
        if k > 2500:  # past the start-up transient
            err.append(pin.log3(R.T @ R_est))
    std = np.std(np.array(err), axis=0)
    # two equal shares of sigma_a sqrt(k_p h / 2) per axis
    predicted = np.sqrt(2.0) * SIGMA_A * np.sqrt(f.k_p * H / 2.0)
    assert np.all(std < 2.0 * predicted), (std, predicted)
    assert np.all(std < SIGMA_A / 5)  # the raw IMU's noise is sigma_a


def test_noises_must_be_positive():
    with pytest.raises(ValueError, match="noises must be > 0"):
        AttitudeFilter(0.0, 5e-3)
