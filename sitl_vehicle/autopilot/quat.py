"""The few quaternion operations the onboard autopilot needs, on plain float tuples.

Quaternions are [w, x, y, z] rotating body FRD to world NED. Plain floats (math module) because
these run in the 500 Hz step, where a numpy array per call costs more than the arithmetic.
"""

from __future__ import annotations

import math

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]


def quat_normalize(q: Quat) -> Quat:
    """Unit quaternion with w >= 0 (the same rotation); raises ValueError on a zero quaternion."""
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 1e-12:
        raise ValueError(f"autopilot/quat.py: cannot normalize quaternion {q!r}")
    if w < 0.0:
        n = -n
    return (w / n, x / n, y / n, z / n)


def quat_multiply(a: Quat, b: Quat) -> Quat:
    """Hamilton product a * b (apply b first, then a, for rotations of vectors)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def quat_rotate(q: Quat, v: Vec3) -> Vec3:
    """R(q) v: a body FRD vector expressed in world NED."""
    w, x, y, z = q
    vx, vy, vz = v
    # t = 2 q_vec x v ; v' = v + w t + q_vec x t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (vx + w * tx + y * tz - z * ty,
            vy + w * ty + z * tx - x * tz,
            vz + w * tz + x * ty - y * tx)


def yaw_from_quat(q: Quat) -> float:
    """Yaw (ZYX Euler, rad, -pi..pi): heading of the body x axis in the NED horizontal plane."""
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Quat:
    """ZYX (yaw, then pitch, then roll) Euler angles to a quaternion FRD->NED."""
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    return (cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def quat_from_thrust_dir_yaw(thrust_dir_ned: Vec3, yaw_rad: float) -> Quat:
    """Attitude whose thrust (body -z) points along ``thrust_dir_ned`` with heading ``yaw_rad``.

    Parameters
    ----------
    thrust_dir_ned : unit vector, NED, the direction the thrust force points (upward: z < 0).
    yaw_rad : desired heading; the body x axis is the projection of (cos yaw, sin yaw, 0)
        onto the plane normal to the thrust.

    Returns
    -------
    q_wxyz, FRD->NED, w >= 0.
    """
    zx, zy, zz = -thrust_dir_ned[0], -thrust_dir_ned[1], -thrust_dir_ned[2]   # body z in NED
    n = math.sqrt(zx * zx + zy * zy + zz * zz)
    if not n > 1e-9:
        raise ValueError(f"autopilot/quat.py: thrust direction {thrust_dir_ned!r} has no length")
    zx, zy, zz = zx / n, zy / n, zz / n
    cx, cy = math.cos(yaw_rad), math.sin(yaw_rad)
    # y_b = z_b x c (c = heading vector), x_b = y_b x z_b
    yx, yy, yz = zy * 0.0 - zz * cy, zz * cx - zx * 0.0, zx * cy - zy * cx
    ny = math.sqrt(yx * yx + yy * yy + yz * yz)
    if ny < 1e-6:   # thrust horizontal along the heading: any y_b normal to z_b will do
        yx, yy, yz = -cy, cx, 0.0
        ny = 1.0
    yx, yy, yz = yx / ny, yy / ny, yz / ny
    xx, xy, xz = yy * zz - yz * zy, yz * zx - yx * zz, yx * zy - yy * zx
    return quat_from_rotmat(((xx, yx, zx), (xy, yy, zy), (xz, yz, zz)))


def quat_from_rotmat(r: tuple[Vec3, Vec3, Vec3]) -> Quat:
    """Rotation matrix R_ned_frd (rows) to a unit quaternion with w >= 0 (Shepperd's method)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = r
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        q = ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        q = ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        q = ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)
    return quat_normalize(q)
