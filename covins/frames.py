"""Frames and attitude: Euler angles, C_b^n, body rates.

Conventions used throughout covins:

- navigation frame n: local level east-north-up (ENU);
- body frame b of the trajectory: forward-right-down (x nose, y right wing,
  z down), the aerospace convention; a sensor frame (the SIGN-III's x down,
  y nose, z right wing) is a fixed permutation of it, owned by the error model;
- Euler angles: yaw (heading, clockwise from true north), pitch (nose up
  positive), roll (right wing down positive), applied in the 3-2-1 order from
  north-east-down to body.

So level flight heading north has C_b^n columns nose -> north (0, 1, 0),
right wing -> east (1, 0, 0), down -> (0, 0, -1).
"""

from __future__ import annotations

import numpy as np

__all__ = ["C_NED_TO_ENU", "dcm_body_to_enu", "euler_rates_to_body_rates", "skew"]

#: Fixed rotation from north-east-down to east-north-up components (its own inverse).
C_NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def dcm_body_to_enu(roll, pitch, yaw):
    """Direction cosine matrix C_b^n from body (FRD) to ENU.

    With c_ = cos, s_ = sin of roll phi, pitch theta, yaw psi, the body-to-NED
    matrix of the 3-2-1 sequence is (Titterton and Weston, Strapdown Inertial
    Navigation Technology, 2nd ed., Eq. 3.47)

        C_b^NED = [[ c_th c_ps, -c_ph s_ps + s_ph s_th c_ps,  s_ph s_ps + c_ph s_th c_ps],
                   [ c_th s_ps,  c_ph c_ps + s_ph s_th s_ps, -s_ph c_ps + c_ph s_th s_ps],
                   [-s_th,       s_ph c_th,                   c_ph c_th               ]]

    and C_b^n = C_NED_TO_ENU @ C_b^NED (swap the first two rows, negate the third).

    Parameters
    ----------
    roll, pitch, yaw : array_like, shape (...)
        Radians.

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    sr, cr = np.sin(roll), np.cos(roll)
    sp, cp = np.sin(pitch), np.cos(pitch)
    sy, cy = np.sin(yaw), np.cos(yaw)
    c = np.empty(np.broadcast(sr, sp, sy).shape + (3, 3))
    c[..., 0, 0] = cp * sy                    # east row = second row of C_b^NED
    c[..., 0, 1] = cr * cy + sr * sp * sy
    c[..., 0, 2] = -sr * cy + cr * sp * sy
    c[..., 1, 0] = cp * cy                    # north row = first row of C_b^NED
    c[..., 1, 1] = -cr * sy + sr * sp * cy
    c[..., 1, 2] = sr * sy + cr * sp * cy
    c[..., 2, 0] = sp                         # up row = minus the down row
    c[..., 2, 1] = -sr * cp
    c[..., 2, 2] = -cr * cp
    return c


def euler_rates_to_body_rates(roll, pitch, roll_rate, pitch_rate, yaw_rate):
    """Body rates omega_nb^b (FRD) from 3-2-1 Euler angle rates.

        p = phi' - psi' sin theta
        q = theta' cos phi + psi' sin phi cos theta
        r = -theta' sin phi + psi' cos phi cos theta

    (Titterton and Weston, Eq. 3.52, inverted.) Rad/s; returns shape (..., 3).
    """
    sr, cr = np.sin(roll), np.cos(roll)
    sp, cp = np.sin(pitch), np.cos(pitch)
    p = roll_rate - yaw_rate * sp
    q = pitch_rate * cr + yaw_rate * sr * cp
    r = -pitch_rate * sr + yaw_rate * cr * cp
    return np.stack([p, q, r], axis=-1)


def skew(v):
    """Cross-product matrix [v x] for vectors of shape (..., 3)."""
    v = np.asarray(v, dtype=float)
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack(
        [np.stack([z, -w, y], -1), np.stack([w, z, -x], -1), np.stack([-y, x, z], -1)], -2
    )
