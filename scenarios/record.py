"""Rerun recordings of runs: the only module that imports rerun.

A run logs through a ``Recorder``; ``NullRecorder`` (the default) does nothing, so the runner
never depends on a viewer. ``RerunRecorder`` writes ``recording.rrd`` (or spawns a viewer) with
its own ``RecordingStream`` per run, so sweeps never mix runs. Everything is logged in metres.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .errors import ConfigurationError, ScenarioError

SIM_TIME = "sim_time"        # the timeline of robot time [s]


class NullRecorder:
    """A recorder that records nothing."""

    enabled = False

    def mesh(self, path: str, vertices, faces, color=(200, 120, 110)) -> None: ...
    def points(self, path: str, points, color=None, values=None, radius=15e-6) -> None: ...
    def path(self, path: str, points, color=(255, 255, 255)) -> None: ...
    def scalar(self, path: str, value: float, step: int = 0) -> None: ...
    def image(self, path: str, image) -> None: ...
    def text(self, path: str, markdown: str) -> None: ...
    def transforms(self, path: str, times, T) -> None: ...
    def series(self, path: str, times, values) -> None: ...
    def moving_points(self, path: str, times, points, color=None, radius=20e-6) -> None: ...
    def moving_arrows(self, path: str, times, origins, vectors, color=None) -> None: ...
    def frames(self, path: str, times, images) -> None: ...
    def indexed(self, path: str, timeline: str, index: int, kind: str, **fields) -> None: ...
    def close(self) -> None: ...
    def discard(self) -> None: ...


class RerunRecorder(NullRecorder):
    """Logs to a Rerun recording: saved to ``rrd_path`` (mode "save") or to a viewer ("spawn")."""

    enabled = True

    def __init__(self, name: str, mode: str, rrd_path: Path | None = None, port: int = 9876):
        """mode "spawn" starts a viewer listening on ``port``, or streams to the one (or to a
        ``rerun --port N --save FILE`` sink) already listening there."""
        import rerun as rr

        self._rr = rr
        self.rec = rr.RecordingStream("eyesim", recording_id=name)
        self.rrd_path = Path(rrd_path) if mode == "save" else None
        if mode == "spawn":
            _spawn(self.rec, port)
        elif mode == "save":
            self.rrd_path.parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(str(self._partial), default_blueprint=blueprint())
        else:
            raise ConfigurationError(f"--rerun: expected 'save' or 'spawn', got {mode!r}")
        self.rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    def mesh(self, path, vertices, faces, color=(200, 120, 110)):
        self.rec.log(path, self._rr.Mesh3D(vertex_positions=np.asarray(vertices, np.float32),
                                           triangle_indices=np.asarray(faces, np.uint32),
                                           albedo_factor=[*color, 255]), static=True)

    def points(self, path, points, color=None, values=None, radius=15e-6):
        colors = distance_colors(values) if values is not None else color
        self.rec.log(path, self._rr.Points3D(np.asarray(points, np.float32), colors=colors,
                                             radii=radius), static=True)

    def path(self, path, points, color=(255, 255, 255)):
        self.rec.log(path, self._rr.LineStrips3D([np.asarray(points, np.float32)],
                                                 colors=[color], radii=5e-6), static=True)

    def scalar(self, path, value, step=0):
        self.rec.set_time("run", sequence=step)
        self.rec.log(path, self._rr.Scalars(float(value)))

    def image(self, path, image):
        self.rec.log(path, self._rr.Image(np.asarray(image)), static=True)

    def text(self, path, markdown):
        self.rec.log(path, self._rr.TextDocument(markdown, media_type="text/markdown"),
                     static=True)

    # over time: one row per sample on the SIM_TIME timeline (seconds of robot time)
    def transforms(self, path, times, T):
        from scipy.spatial.transform import Rotation

        T = np.asarray(T, dtype=float)
        quat = Rotation.from_matrix(T[:, :3, :3]).as_quat()         # xyzw, as rerun takes it
        self._columns(path, times, self._rr.Transform3D.columns(
            translation=T[:, :3, 3].astype(np.float32), quaternion=quat.astype(np.float32)))

    def series(self, path, times, values):
        self._columns(path, times, self._rr.Scalars.columns(
            scalars=np.asarray(values, dtype=float)))

    def moving_points(self, path, times, points, color=None, radius=20e-6):
        n = len(times)
        self._columns(path, times, self._rr.Points3D.columns(
            positions=np.asarray(points, np.float32), radii=np.full(n, radius, np.float32),
            colors=None if color is None else np.tile(np.asarray(color, np.uint8), (n, 1))))

    def moving_arrows(self, path, times, origins, vectors, color=None):
        n = len(times)
        self._columns(path, times, self._rr.Arrows3D.columns(
            origins=np.asarray(origins, np.float32), vectors=np.asarray(vectors, np.float32),
            radii=np.full(n, 4e-6, np.float32),
            colors=None if color is None else np.tile(np.asarray(color, np.uint8), (n, 1))))

    def frames(self, path, times, images):
        for t, image in zip(times, images):
            self.rec.set_time(SIM_TIME, duration=float(t))
            self.rec.log(path, self._rr.Image(np.asarray(image)))

    def indexed(self, path, timeline, index, kind, **fields):
        """One ``kind`` ("image", "points3d", "points2d") at ``index`` of a sequence
        ``timeline`` (a B-scan of the volume, a registration step)."""
        self.rec.set_time(timeline, sequence=int(index))
        if kind == "image":
            self.rec.log(path, self._rr.Image(np.asarray(fields["image"])))
        elif kind == "points2d":
            self.rec.log(path, self._rr.Points2D(np.asarray(fields["points"], np.float32),
                                                 colors=fields.get("color"), radii=1.0))
        else:
            values = fields.get("values")
            colors = distance_colors(values, fields.get("vmax")) if values is not None \
                else fields.get("color")
            self.rec.log(path, self._rr.Points3D(np.asarray(fields["points"], np.float32),
                                                 colors=colors, labels=fields.get("labels"),
                                                 radii=fields.get("radius", 15e-6)))

    def _columns(self, path, times, columns):
        self.rec.send_columns(path, indexes=[self._rr.TimeColumn(
            SIM_TIME, duration=np.asarray(times, dtype=float))], columns=columns)

    @property
    def _partial(self) -> Path:
        """Where a recording is written until its run has finished."""
        return self.rrd_path.with_name(f".{self.rrd_path.name}.partial")

    def close(self):
        """Finish the recording; a saved one replaces the folder's earlier recording."""
        self.rec.flush()
        self.rec.disconnect()
        if self.rrd_path is not None:
            os.replace(self._partial, self.rrd_path)

    def discard(self):
        """Close and delete the half-written recording (the run failed); an earlier recording
        of the folder stays."""
        self.rec.disconnect()
        if self.rrd_path is not None:
            self._partial.unlink(missing_ok=True)


def _spawn(rec, port: int) -> None:
    """Stream to a viewer on ``port``, starting one if none listens."""
    try:
        rec.spawn(port=port, default_blueprint=blueprint())
    except Exception as exc:          # the viewer is a separate program: any failure to start
        raise ScenarioError(f"--rerun spawn: could not start or reach a Rerun viewer on port "
                            f"{port} ({exc}); install the viewer (pip install rerun-sdk puts "
                            f"`rerun` on PATH) or use --rerun save") from None


def distance_colors(values, vmax: float | None = None) -> np.ndarray:
    """(N, 3) uint8 colours of distances [m]: blue (0) -> red (vmax, default 95th percentile)."""
    v = np.asarray(values, dtype=float)
    top = vmax if vmax is not None else max(float(np.percentile(v, 95)), 1e-12)
    t = np.clip(v / top, 0.0, 1.0)[:, None]
    return (255 * ((1 - t) * np.array([0.15, 0.35, 0.9]) + t * np.array([0.9, 0.15, 0.1]))
            ).astype(np.uint8)


def blueprint():
    """3-D scene beside the M-scan, the B-scan, the robot's scalars over time, the metrics and
    the run summary."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="scene", origin="/"),
            rrb.Vertical(rrb.Spatial2DView(name="M-scan", origin="/iioct/mscan"),
                         rrb.Spatial2DView(name="B-scan", origin="/oct/bscan"),
                         rrb.TimeSeriesView(name="robot", origin="/timeline"),
                         rrb.TimeSeriesView(name="metrics", origin="/metrics"),
                         rrb.TextDocumentView(name="summary", origin="/summary")),
            column_shares=[3, 2]),
        collapse_panels=True)


def make_recorder(mode: str, name: str, rrd_path: Path | None, port: int = 9876):
    """NullRecorder for mode "off", else a RerunRecorder (``port``: the viewer's, for spawn)."""
    return NullRecorder() if mode == "off" else RerunRecorder(name, mode, rrd_path, port)
