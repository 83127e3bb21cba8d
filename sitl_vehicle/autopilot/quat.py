"""Quaternion helpers of the autopilot: the vehicle's rotation module plus the thrust-direction ones.

Quaternions are [w, x, y, z] rotating body FRD to world NED. Every general conversion lives in
sitl_vehicle/physics/rotation.py (one module for them all) and is re-exported here; this module
adds only what the position hold needs: the attitude from a thrust direction and a yaw. Plain
floats (math module) because these run in the 500 Hz step.
"""

from __future__ import annotations

import math

from sitl_vehicle.physics.rotation import (  # noqa: F401  (re-exported)
    Quat,
    Vec3,
    quat_conjugate,
    quat_from_euler,
    quat_multiply,
    quat_normalize,
    rotate_frd_to_ned,
    yaw_of as yaw_from_quat,
)


def quat_from_thrust_dir_yaw(thrust_dir_ned: Vec3, yaw_rad: float) -> Quat:
    """Attitude whose thrust (body -z) points along ``thrust_dir_ned`` with heading ``yaw_rad``.

    Parameters
    ----------
    thrust_dir_ned : unit vector, NED, the direction the thrust force points (upward: z < 0).
    yaw_rad : desired heading; as PX4 builds it, the body x axis lies in the vertical plane
        of the heading (normal to (-sin yaw, cos yaw, 0)).

    Returns
    -------
    q_wxyz, FRD->NED, w >= 0.
    """
    zx, zy, zz = -thrust_dir_ned[0], -thrust_dir_ned[1], -thrust_dir_ned[2]   # body z in NED
    n = math.sqrt(zx * zx + zy * zy + zz * zz)
    if not n > 1e-9:
        raise ValueError(f"autopilot/quat.py: thrust direction {thrust_dir_ned!r} has no length")
    zx, zy, zz = zx / n, zy / n, zz / n
    # as PX4's bodyzToAttitude: y_c = (-sin yaw, cos yaw, 0), x_b = y_c x z_b, y_b = z_b x x_b
    ycx, ycy = -math.sin(yaw_rad), math.cos(yaw_rad)
    xx, xy, xz = ycy * zz, -ycx * zz, ycx * zy - ycy * zx
    nx = math.sqrt(xx * xx + xy * xy + xz * xz)
    if nx < 1e-6:   # thrust horizontal along y_c: any x_b normal to z_b will do
        xx, xy, xz = 0.0, 0.0, 1.0 if zy * ycy + zx * ycx > 0.0 else -1.0
        nx = 1.0
    xx, xy, xz = xx / nx, xy / nx, xz / nx
    yx, yy, yz = zy * xz - zz * xy, zz * xx - zx * xz, zx * xy - zy * xx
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
