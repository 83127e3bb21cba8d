"""Every frame and quaternion conversion of the ground station, in one tested place.

Conventions (MAVLink's, and the rest of windback's):

- world frame NED (x north, y east, z down), body frame FRD (x forward, y right, z down);
- quaternions are ``[w, x, y, z]`` (scalar first, Hamilton product) and rotate a vector from
  body FRD to world NED: ``v_ned = R_ned_frd @ v_frd`` with ``R_ned_frd = quat_to_rotmat(q)``;
- Euler angles are the aerospace ZYX sequence (yaw about z, then pitch about the new y, then
  roll about the new x): ``R_ned_frd = Rz(yaw) @ Ry(pitch) @ Rx(roll)``, as PX4 and MAVLink's
  ATTITUDE message use them. Positive yaw turns the nose from north towards east, positive
  pitch raises the nose, positive roll lowers the right side.

Functions take any sequence of floats and return ``numpy`` arrays (``float64``). They are
pure: no state, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = [
    "FrameError",
    "THRUST_DIR_MIN_UP_COMPONENT",
    "quat_normalize",
    "quat_conjugate",
    "quat_multiply",
    "quat_rotate",
    "quat_to_rotmat",
    "rotmat_to_quat",
    "quat_to_euler",
    "euler_to_quat",
    "yaw_from_quat",
    "tilt_from_quat",
    "quat_from_thrust_dir_yaw",
    "wrap_angle",
]

#: Smallest norm accepted for a quaternion or a direction before it is called degenerate.
_MIN_NORM = 1e-9

#: quat_from_thrust_dir_yaw needs the thrust to point at least this much upwards (the cosine
#: of the tilt): at a tilt of 90 deg or more "keep the heading" has no unique answer.
THRUST_DIR_MIN_UP_COMPONENT = 1e-6


class FrameError(ValueError):
    """A frame conversion got an input outside its domain (zero quaternion, bad shape, ...)."""


def _as_quat(q_wxyz: Sequence[float], origin: str) -> tuple[float, float, float, float]:
    if len(q_wxyz) != 4:
        raise FrameError(f"{origin}: expected a quaternion [w, x, y, z], got {len(q_wxyz)} values")
    w, x, y, z = (float(c) for c in q_wxyz)
    return w, x, y, z


def quat_normalize(q_wxyz: Sequence[float]) -> np.ndarray:
    """Return ``q / |q|`` with the sign chosen so that ``w >= 0``.

    ``q`` and ``-q`` are the same rotation; the non-negative scalar part makes the
    representation unique (up to ``w == 0``), which keeps logs and tests comparable.

    Raises
    ------
    FrameError
        If the norm is below 1e-9 or not finite.
    """
    w, x, y, z = _as_quat(q_wxyz, "quat_normalize()")
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(n) or n < _MIN_NORM:
        raise FrameError(f"quat_normalize(): cannot normalize {list(q_wxyz)} (norm {n})")
    if w < 0.0:
        n = -n
    return np.array([w / n, x / n, y / n, z / n])


def quat_conjugate(q_wxyz: Sequence[float]) -> np.ndarray:
    """Conjugate ``[w, -x, -y, -z]``: the inverse rotation for a unit quaternion (NED->FRD)."""
    w, x, y, z = _as_quat(q_wxyz, "quat_conjugate()")
    return np.array([w, -x, -y, -z])


def quat_multiply(q1_wxyz: Sequence[float], q2_wxyz: Sequence[float]) -> np.ndarray:
    """Hamilton product ``q1 * q2``.

    Composition follows the rotation matrices: ``R(q1 * q2) = R(q1) @ R(q2)``, i.e. ``q2`` is
    applied first. Example: ``q_ned_frd = q_ned_a * q_a_frd``.
    """
    w1, x1, y1, z1 = _as_quat(q1_wxyz, "quat_multiply()")
    w2, x2, y2, z2 = _as_quat(q2_wxyz, "quat_multiply()")
    return np.array([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ])


def quat_to_rotmat(q_wxyz: Sequence[float]) -> np.ndarray:
    """Rotation matrix ``R_ned_frd`` (3x3) of a quaternion; the input is normalized first.

    The columns of ``R_ned_frd`` are the body axes (forward, right, down) expressed in NED.
    """
    w, x, y, z = _as_quat(q_wxyz, "quat_to_rotmat()")
    n2 = w * w + x * x + y * y + z * z
    if not math.isfinite(n2) or n2 < _MIN_NORM * _MIN_NORM:
        raise FrameError(f"quat_to_rotmat(): degenerate quaternion {list(q_wxyz)}")
    s = 2.0 / n2
    wx, wy, wz = s * w * x, s * w * y, s * w * z
    xx, xy, xz = s * x * x, s * x * y, s * x * z
    yy, yz, zz = s * y * y, s * y * z, s * z * z
    return np.array([
        [1.0 - (yy + zz), xy - wz, xz + wy],
        [xy + wz, 1.0 - (xx + zz), yz - wx],
        [xz - wy, yz + wx, 1.0 - (xx + yy)],
    ])


def quat_rotate(q_wxyz: Sequence[float], v: Sequence[float]) -> np.ndarray:
    """Rotate a body FRD vector into NED: ``R_ned_frd(q) @ v``."""
    return quat_to_rotmat(q_wxyz) @ np.asarray(v, dtype=float)


def rotmat_to_quat(R_ned_frd: np.ndarray | Sequence[Sequence[float]]) -> np.ndarray:
    """Quaternion ``[w, x, y, z]`` (``w >= 0``, unit) of a rotation matrix.

    Shepperd's method: the largest of the four squared components is taken from the diagonal
    and the others from the off-diagonal terms, so the result is accurate for every rotation
    (no division by a small number). The matrix is assumed orthonormal.
    """
    R = np.asarray(R_ned_frd, dtype=float)
    if R.shape != (3, 3):
        raise FrameError(f"rotmat_to_quat(): expected a 3x3 matrix, got shape {R.shape}")
    m00, m01, m02 = R[0, 0], R[0, 1], R[0, 2]
    m10, m11, m12 = R[1, 0], R[1, 1], R[1, 2]
    m20, m21, m22 = R[2, 0], R[2, 1], R[2, 2]
    tr = m00 + m11 + m22
    if tr >= m00 and tr >= m11 and tr >= m22:
        s = 2.0 * math.sqrt(max(1.0 + tr, 0.0))
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 >= m11 and m00 >= m22:
        s = 2.0 * math.sqrt(max(1.0 + m00 - m11 - m22, 0.0))
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 >= m22:
        s = 2.0 * math.sqrt(max(1.0 + m11 - m00 - m22, 0.0))
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = 2.0 * math.sqrt(max(1.0 + m22 - m00 - m11, 0.0))
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    return quat_normalize(q)


def quat_to_euler(q_wxyz: Sequence[float]) -> tuple[float, float, float]:
    """ZYX Euler angles ``(roll_rad, pitch_rad, yaw_rad)`` of a quaternion.

    Roll and yaw are in (-pi, pi], pitch in [-pi/2, pi/2]. At pitch = +-90 deg (gimbal lock)
    roll and yaw are not separable; the formula then returns a valid pair.
    """
    w, x, y, z = quat_normalize(q_wxyz)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sin_pitch = 2.0 * (w * y - z * x)
    pitch = math.asin(max(-1.0, min(1.0, sin_pitch)))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def euler_to_quat(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Quaternion of the ZYX Euler angles: ``q = q_z(yaw) * q_y(pitch) * q_x(roll)``."""
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    return quat_normalize((
        cy * cp * cr + sy * sp * sr,
        cy * cp * sr - sy * sp * cr,
        cy * sp * cr + sy * cp * sr,
        sy * cp * cr - cy * sp * sr,
    ))


def yaw_from_quat(q_wxyz: Sequence[float]) -> float:
    """ZYX yaw (heading) in rad, (-pi, pi]: the angle from north to the horizontal projection
    of the body x axis, positive towards east."""
    w, x, y, z = _as_quat(q_wxyz, "yaw_from_quat()")
    return math.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z)


def tilt_from_quat(q_wxyz: Sequence[float]) -> float:
    """Tilt in rad, [0, pi]: the angle between the body z axis (down, FRD) and NED down."""
    R = quat_to_rotmat(q_wxyz)
    return math.acos(max(-1.0, min(1.0, R[2, 2])))


def wrap_angle(angle_rad: float) -> float:
    """Wrap an angle into [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def quat_from_thrust_dir_yaw(thrust_dir_ned: Sequence[float], yaw_rad: float) -> np.ndarray:
    """Attitude whose thrust points along ``thrust_dir_ned`` and whose heading is ``yaw_rad``.

    The thrust of a multirotor acts along body -z (FRD), so the body z axis is
    ``b3 = -thrust_dir / |thrust_dir|``. The body x axis is chosen in the vertical plane that
    contains the desired heading, ``b1 = (y_c x b3) / |y_c x b3|`` with
    ``y_c = [-sin(yaw), cos(yaw), 0]``, and ``b2 = b3 x b1``. Then the ZYX yaw of the result
    equals ``yaw_rad`` exactly for every tilt below 90 deg (not just approximately, as with
    the projection of ``[cos(yaw), sin(yaw), 0]`` onto the plane normal to ``b3``), and the
    construction has no singularity there: ``|y_c x b3| >= b3_z > 0``. This is PX4's
    ``ControlMath::bodyzToAttitude`` (NED as well).

    Parameters
    ----------
    thrust_dir_ned : 3 floats
        Direction the thrust force points, NED (need not be unit). Hover: ``[0, 0, -1]``.
    yaw_rad : float
        Heading to hold, rad, ZYX yaw (0 = north, positive towards east).

    Returns
    -------
    np.ndarray
        Unit quaternion ``[w, x, y, z]`` (``w >= 0``), FRD -> NED.

    Raises
    ------
    FrameError
        If the direction is zero or not finite, or tilts 90 deg or more from up (the thrust
        does not point upwards by at least ``THRUST_DIR_MIN_UP_COMPONENT``): there the heading
        has no unique meaning. The position controller limits the tilt well below that.
    """
    if len(thrust_dir_ned) != 3:
        raise FrameError(
            f"quat_from_thrust_dir_yaw(): expected 3 values for thrust_dir_ned, got {len(thrust_dir_ned)}")
    dx, dy, dz = (float(c) for c in thrust_dir_ned)
    n = math.sqrt(dx * dx + dy * dy + dz * dz)
    if not math.isfinite(n) or n < _MIN_NORM:
        raise FrameError(f"quat_from_thrust_dir_yaw(): degenerate thrust direction {list(thrust_dir_ned)}")
    # body z (down) = -thrust direction
    b3x, b3y, b3z = -dx / n, -dy / n, -dz / n
    if b3z < THRUST_DIR_MIN_UP_COMPONENT:
        raise FrameError(
            "quat_from_thrust_dir_yaw(): thrust direction "
            f"{[dx, dy, dz]} tilts {math.degrees(math.acos(max(-1.0, min(1.0, b3z)))):.1f} deg from up; "
            "the heading is undefined at 90 deg or more")
    if not math.isfinite(yaw_rad):
        raise FrameError(f"quat_from_thrust_dir_yaw(): yaw_rad is not finite ({yaw_rad})")
    ycx, ycy = -math.sin(yaw_rad), math.cos(yaw_rad)  # y_c = [ycx, ycy, 0]
    # b1 = y_c x b3
    b1x, b1y, b1z = ycy * b3z, -ycx * b3z, ycx * b3y - ycy * b3x
    n1 = math.sqrt(b1x * b1x + b1y * b1y + b1z * b1z)
    b1x, b1y, b1z = b1x / n1, b1y / n1, b1z / n1
    # b2 = b3 x b1
    b2x = b3y * b1z - b3z * b1y
    b2y = b3z * b1x - b3x * b1z
    b2z = b3x * b1y - b3y * b1x
    R = np.array([[b1x, b2x, b3x], [b1y, b2y, b3y], [b1z, b2z, b3z]])
    return rotmat_to_quat(R)
