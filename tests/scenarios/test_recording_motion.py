"""The recording shows the run over time: robot, instrument and eye meshes under /world/robot
and /world/eye with their poses on the sim_time timeline, the tip frame at every sample, the
beams, the M-scan growing, the robot's scalars; long scans decimated for the view only."""

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rerun.chunk as rrc

from scenarios.overrides import with_values
from scenarios.record import NullRecorder, make_recorder
from scenarios.registration.acquire import Acquirer
from scenarios.registration.motion_log import _mscan, kept_samples, tip_frames
from scenarios.registration.runner import run
from scenarios.schema import load
from scenarios.shipped import REGISTRATION_FILES

pytestmark = pytest.mark.slow      # a registration run of the simulator

# the porcine eye on its orbit (realistic world), judged against its own cloud, a small OCT
FAST = {"evaluation.reference": "trajectory", "oct.grid": [256, 64]}


class Calls(NullRecorder):
    """A recorder that keeps what it is given."""

    enabled = True

    def __init__(self):
        self.calls = {}

    def __getattribute__(self, name):
        if name in ("mesh", "points", "path", "scalar", "image", "text", "transforms",
                    "series", "moving_points", "moving_arrows", "frames", "indexed"):
            return lambda path, *a, **k: self.calls.setdefault(name, {}).setdefault(
                path, []).append((a, k))
        return object.__getattribute__(self, name)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    scn = with_values(load(REGISTRATION_FILES / "porcine_T2_S3.toml"), FAST)
    acquirer, calls = Acquirer(), Calls()
    out = run(scn, acquirer, calls)
    path = tmp_path_factory.mktemp("rec") / "recording.rrd"
    rec = make_recorder("save", "motion", path)
    run(scn, acquirer, rec)
    rec.close()
    return out, calls.calls, path


def _rows(path: Path) -> dict[str, list]:
    rows: dict[str, list] = {}
    for chunk in rrc.RrdReader(path).stream():
        rows.setdefault(chunk.entity_path, []).append((chunk.num_rows, chunk.timeline_names,
                                                       chunk.is_static))
    return rows


def test_the_recording_verifies_and_has_a_row_per_sample_for_the_tip(recorded):
    out, _, path = recorded
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent))
    verify = subprocess.run([rerun, "rrd", "verify", str(path)], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr[-2000:]
    rows = _rows(path)
    tip = rows["/world/tip"]
    assert all("sim_time" in names for _, names, _ in tip)
    n = sum(k for k, _, _ in tip)
    assert n == out.figures["n_iioct_points"] + out.figures["n_iioct_dropouts"]
    links = [e for e in rows if e.startswith("/world/robot/") and e.count("/") == 3]
    assert {"/world/robot/pitch_link", "/world/robot/yaw_link"} <= set(links)
    assert sum(k for k, names, _ in rows["/world/robot/pitch_link"] if "sim_time" in names) == n
    assert all(static for _, _, static in rows["/world/robot/pitch_link/pitch_arc"])
    assert "/world/eye/eye/retina" in rows and "/timeline/eye_rotation_deg" in rows


def test_robot_meshes_beams_and_scalars_are_logged(recorded):
    out, calls, _ = recorded
    meshes = calls["mesh"]
    assert any(p.startswith("/world/robot/") for p in meshes)
    assert any(p.startswith("/world/eye/") for p in meshes)
    (times, origins, vectors), _ = calls["moving_arrows"]["/world/iioct/beam"][0]
    assert len(times) == out.figures["n_iioct_points"]
    np.testing.assert_allclose(origins + vectors, out.target_points, atol=1e-12)
    assert {"/timeline/tracking_error_um", "/timeline/eye_rotation_deg",
            "/timeline/rcm_deviation_um"} <= set(calls["series"])


def test_the_bscans_and_the_registration_steps_are_on_index_timelines(recorded):
    out, calls, _ = recorded
    bscans = calls["indexed"]["/oct/bscans"]
    assert [a[:3] for a, _ in bscans] == [("bscan", w, "image") for w in range(0, 64, 2)]
    assert len(calls["indexed"]["/oct/bscans/surface"]) == len(bscans)
    steps = sorted(calls["indexed"]["/registration/oct"], key=lambda c: c[0][1])
    icp = out.result.icp
    assert len(icp.path) == icp.iterations + 1
    np.testing.assert_allclose(icp.path[-1], icp.T, atol=1e-12)
    assert [a[1] for a, _ in steps] == list(range(len(steps))) and len(steps) > 4
    np.testing.assert_array_equal(steps[-1][1]["points"], out.result.registered)
    assert [k["values"] is None for _, k in steps[:3]] == [True, True, False]
    assert all(k["values"] is not None for _, k in steps[3:])
    # the registered step's colours are the run's own distances (its reference is its cloud)
    np.testing.assert_allclose(steps[-1][1]["values"], out.distances, rtol=0, atol=1e-15)
    (_, labelled), = calls["indexed"]["/registration/fiducials"]
    assert labelled["labels"][0] == "F1"


def test_the_mscan_grows_and_long_scans_are_decimated_for_the_view():
    rng = np.random.default_rng(0)
    mscan = rng.integers(1, 255, (3000, 1024), dtype=np.uint8)
    calls = Calls()
    _mscan(calls, mscan, np.arange(3000) / 40.0, 10)
    (times, images), _ = calls.calls["frames"]["/iioct/mscan"][0]
    filled = [int((np.asarray(im) > 0).any(axis=0).sum()) for im in images]
    assert len(filled) == 10 and filled == sorted(filled) and filled[-1] == images[-1].shape[1]
    assert images[-1].shape[0] <= 256 and images[-1].shape[1] <= 600
    keep = kept_samples(40401, 5000)
    assert len(keep) == 5000 and keep[0] == 0 and keep[-1] == 40400
    np.testing.assert_array_equal(kept_samples(30, 5000), np.arange(30))
    T = tip_frames(np.zeros((2, 3)), np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]))
    np.testing.assert_allclose(T[:, :3, :3] @ np.swapaxes(T[:, :3, :3], 1, 2),
                               np.tile(np.eye(3), (2, 1, 1)), atol=1e-12)
    np.testing.assert_allclose(T[:, :3, 2], [[0, 0, -1], [1, 0, 0]])


EYESIM = [sys.executable, "-c", "from scenarios.cli import main; main()"]


def test_eyesim_view_serves_the_web_viewer_and_refuses_a_folder_without_one(recorded, tmp_path):
    import socket
    import time
    import urllib.request

    bad = subprocess.run(EYESIM + ["view", str(tmp_path)], capture_output=True, text=True)
    assert bad.returncode == 2 and "recording.rrd" in bad.stderr and "Traceback" not in bad.stderr
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    viewer = subprocess.Popen(EYESIM + ["view", str(recorded[2]), "--web", "--port", str(port)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        status = None
        for _ in range(100):
            try:
                status = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=1).status
                break
            except OSError:
                time.sleep(0.2)
        assert status == 200
    finally:
        viewer.terminate()
        viewer.wait(10)
        subprocess.run(["pkill", "-f", f"web-viewer-port {port}"], capture_output=True)
