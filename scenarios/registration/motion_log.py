"""The run as it happened, for the recording (``scenarios.record``): the robot, instrument and
eye meshes under entity paths that mirror the frames (/world/robot/..., /world/eye/...), their
poses on the ``sim_time`` timeline (robot time [s]) at every kept sample, the tip frame, each
A-scan's beam and the retina point it measured, the M-scan growing, and the tracking error,
eye rotation and RCM deviation as scalars. ``RecordingSpec.max_samples`` decimates long scans
for the view; the data (clouds, figures) are never decimated.
"""

from __future__ import annotations

import re

import numpy as np

from sim.eye_body import rotation_angles
from sim.visual import body_poses, geom_meshes

MSCAN_ROWS, MSCAN_COLUMNS = 256, 600       # the M-scan image's largest size [px]


def record_motion(rec, scene, target, recording) -> None:
    """Log the scan of ``target`` (an ``acquire.IioctCloud``) in ``scene``; ``recording``: the
    RecordingSpec (max_samples, mscan_frames)."""
    m = target.scan.motion
    keep = kept_samples(len(m.times), recording.max_samples)
    times = m.times[keep]
    eye_poses = None if m.truth.eye_poses is None else m.truth.eye_poses[keep]
    _bodies(rec, scene, times, m.truth.joint_positions[keep], eye_poses)
    rec.transforms("/world/tip", times, tip_frames(m.truth.positions[keep],
                                                   m.truth.directions[keep]))
    _beams(rec, target, keep)
    _mscan(rec, target.scan.mscan.mscan, m.times, recording.mscan_frames)
    _scalars(rec, scene, m, keep)


def kept_samples(n: int, max_samples: int) -> np.ndarray:
    """Indices of at most ``max_samples`` of n samples, evenly spread, the last kept."""
    if n <= max_samples:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, max_samples)).astype(int))


def entity(scene, body: str) -> str:
    """The entity path of a body: /world/eye/<part> for the eye and the head that carries it,
    /world/robot/<part> for the robot and its instrument (nested names joined by '.')."""
    head, _, rest = body.partition("/")
    part = _safe(rest.strip("/").replace("/", ".")) or "root"
    if head == scene.eye.name:
        return f"/world/eye/{part}"
    if head == "head":
        return "/world/eye/head"
    return f"/world/robot/{part}"


def _safe(name: str) -> str:
    """``name`` with every character an entity path part cannot hold made "_"."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name)


def _bodies(rec, scene, times, joints, eye_poses) -> None:
    poses = body_poses(scene, joints, eye_poses)
    for g in geom_meshes(scene.model):
        if g.body != "world":
            rec.mesh(f"{entity(scene, g.body)}/{_safe(g.name.split('/')[-1])}", g.vertices,
                     g.faces,
                     color=tuple(int(255 * c) for c in g.rgba[:3]))
    for body, T in poses.items():
        if body != "world":
            rec.transforms(entity(scene, body), times, T)


def tip_frames(positions: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """(T, 4, 4) frames at the tip positions with +z along the beam directions (T, 3)."""
    z = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    helper = np.where(np.abs(z[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    T = np.tile(np.eye(4), (len(z), 1, 1))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3] = x, np.cross(z, x), z, positions
    return T


def _beams(rec, target, keep: np.ndarray) -> None:
    """Each kept A-scan with a detection: the beam from the measured tip to the point it
    measured (eq. 1), and that point."""
    m = target.scan.motion
    hits = np.full((len(m.times), 3), np.nan)
    hits[target.valid] = target.points
    ok = keep[np.isfinite(hits[keep, 0])]
    rec.moving_arrows("/world/iioct/beam", m.times[ok], m.positions[ok],
                      hits[ok] - m.positions[ok], color=(80, 200, 255))
    rec.moving_points("/world/iioct/hit", m.times[ok], hits[ok], color=(80, 200, 255))


def _mscan(rec, mscan: np.ndarray, times: np.ndarray, frames: int) -> None:
    """The M-scan (T, px) as an image (depth down, records across) that grows over time."""
    step_t = max(1, int(np.ceil(len(mscan) / MSCAN_COLUMNS)))
    step_px = max(1, int(np.ceil(mscan.shape[1] / MSCAN_ROWS)))
    image = mscan[::step_t, ::step_px].T                       # (rows, columns)
    ends = kept_samples(len(mscan), frames)
    images = [np.where(np.arange(image.shape[1]) <= e // step_t, image, 0).astype(np.uint8)
              for e in ends]
    rec.frames("/iioct/mscan", times[ends], images)


def _scalars(rec, scene, m, keep: np.ndarray) -> None:
    """Tracking error [µm] of the measured tip against the commanded path; for a mobile eye its
    rotation [deg] and, through a trocar, the port's distance from the RCM [µm]."""
    times = m.times[keep]
    error = np.linalg.norm(m.positions[keep] - m.commanded[keep], axis=1) * 1e6
    rec.series("/timeline/tracking_error_um", times, error)
    poses, eye = m.truth.eye_poses, scene.mobile
    if poses is None or eye is None:
        return
    rec.series("/timeline/eye_rotation_deg", times,
               np.rad2deg(rotation_angles(eye.T_world_eye, poses[keep])))
    if eye.mount.trocar and eye.rcm_world is not None:
        rec.series("/timeline/rcm_deviation_um", times,
                   np.linalg.norm(eye.ports(poses[keep]) - eye.rcm_world, axis=1) * 1e6)
