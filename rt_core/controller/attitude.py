"""Torso attitude from the IMU's orientation and its gyro: a complementary filter on SO(3) with
gyro-bias estimation (Mahony, Hamel, Pflimlin 2008, the explicit complementary filter):

    R <- R Exp((w_gyro - b) h)               (the gyro's rotation over the interval)
    e = Log(R^T R_imu)                       (then the error to this reading, body frame)
    R <- R Exp(k_p e h),                     b <- b - k_i e h

The IMU's orientation is trusted below the crossover frequency k_p and the integrated gyro above
it. The crossover lies where the two noises weigh alike: white orientation noise sigma_a (rad) and
gyro noise sigma_g (rad/s) give the same error for k_p = sigma_g / sigma_a, each then about
sigma_a sqrt(k_p h / 2). k_i = k_p^2 / 4 damps the bias loop critically. A constant orientation
bias of the IMU passes through (nothing here observes it); a gyro bias is estimated.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin


class AttitudeFilter:
    def __init__(self, orientation_noise: float, gyro_noise: float) -> None:
        """``orientation_noise``: std of the IMU's orientation (rad); ``gyro_noise``: std of its
        rate (rad/s), both per reading (the sensor's specification)."""
        if not (orientation_noise > 0 and gyro_noise > 0):
            raise ValueError(
                f"attitude filter: noises must be > 0, got {orientation_noise}, {gyro_noise}"
            )
        self.k_p = gyro_noise / orientation_noise
        self.k_i = 0.25 * self.k_p**2
        self.R: np.ndarray | None = None
        self.bias = np.zeros(3)

    def reset(self) -> None:
        self.R = None
        self.bias = np.zeros(3)

    def update(
        self, R_imu: np.ndarray, gyro: np.ndarray, h: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """The filtered torso rotation (world from torso) and angular velocity (torso frame, bias
        removed) after one reading, ``h`` s after the previous one."""
        if self.R is None:
            self.R = np.array(R_imu, dtype=float)
            return self.R.copy(), np.asarray(gyro, dtype=float) - self.bias
        omega = np.asarray(gyro, dtype=float) - self.bias
        R = self.R @ pin.exp3(omega * h)
        e = pin.log3(R.T @ R_imu)  # both of this reading's time
        self.R = R @ pin.exp3(self.k_p * h * e)
        self.bias = self.bias - self.k_i * h * e
        return self.R.copy(), omega
