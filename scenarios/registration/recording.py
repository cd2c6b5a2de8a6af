"""What a registration run logs to its recorder (``scenarios.record``): the scene over time
(``motion_log``), the B-scans and the registration step by step (``stages_log``), the tip
path, the clouds at every stage, fiducials, the distance colouring, figures."""

from __future__ import annotations

from .evaluation import true_fiducials
from .motion_log import record_motion
from .stages_log import record_bscans, record_stages


def record_run(rec, scene, name: str, oct_cloud, target, reference, out, recording) -> None:
    """Scene over time, tip path, clouds per stage, fiducials, distance colouring, a B-scan,
    figures; ``recording``: the RecordingSpec."""
    if not rec.enabled:
        return
    res, distances, fig = out.result, out.distances, out.figures
    record_motion(rec, scene, target, recording)
    rec.path("/world/tip_path", target.scan.motion.positions)
    rec.points("/clouds/iioct", target.points, color=(80, 200, 255))
    if reference is not target:
        rec.points("/clouds/iioct_reference", reference.points, color=(150, 150, 255),
                   radius=10e-6)
    for stage in ("raw", "corrected", "aligned", "registered"):
        rec.points(f"/clouds/oct_{stage}", getattr(res, stage), color=(255, 180, 60))
    rec.points("/clouds/oct_by_distance", res.registered, values=distances)
    rec.points("/fiducials/true", true_fiducials(scene.truth), color=(255, 60, 200), radius=60e-6)
    rec.points("/fiducials/registered", res.fiducials_registered, color=(60, 255, 120),
               radius=60e-6)
    volume = oct_cloud.cscan.volume
    rec.image("/oct/bscan", volume[:, :, volume.shape[2] // 2].T)
    record_bscans(rec, oct_cloud, recording.bscan_every)
    record_stages(rec, res, target.points, out.target_landmarks)
    for key in ("cd_um", "mfme_um", "radius_oct_after_cc_mm"):
        rec.scalar(f"/metrics/{key}", fig[key])
    cc = res.config.curvature_correction
    rec.text("/summary", f"# {name}\nCC: {cc}; "
                         f"CD {fig['cd_um']:.1f} µm; MFME {fig['mfme_um']:.1f} µm "
                         f"(against the {fig['evaluation_reference']} reference)")

