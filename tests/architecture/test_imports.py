import subprocess
import sys

FORBIDDEN = ("mujoco", "dm_control", "pinocchio", "trimesh", "rerun")


def test_octreg_imports_no_simulator_or_viewer_library():
    code = ("import sys, octreg; "
            f"bad = [m for m in {FORBIDDEN!r} if m in sys.modules]; "
            "print(','.join(bad)); sys.exit(1 if bad else 0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, f"octreg pulled in: {out.stdout.strip()} {out.stderr[-500:]}"


def test_sim_does_not_import_octreg():
    code = "import sys, sim, sim.eye, sim.oct, sim.oct.fan, sim.calibration.render, sim.synthetic; sys.exit('octreg' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
