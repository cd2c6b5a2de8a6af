import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "disable")      # headless: no OpenGL backend needed
sys.path.insert(0, str(Path(__file__).parent))


# the longest files (about 50-190 s of work each on two cores), in the order that xdist's
# round-robin start hands them to two workers about evenly; only the run's balance depends on it
_LONGEST = ("test_calibration_run.py", "test_scenarios.py", "test_calibration_retina.py",
            "test_targeting_run.py", "test_backends.py", "test_cli.py")


def pytest_collection_modifyitems(config, items):
    """The longest files first, then the other files with end-to-end runs (a test marked
    slow), then the rest, each file's tests in their order: the workers start on the long
    files and the short ones fill the end of the run."""
    slow = {item.path for item in items if item.get_closest_marker("slow")}

    def rank(item):
        name = item.path.name
        if name in _LONGEST:
            return _LONGEST.index(name)
        return len(_LONGEST) + (item.path not in slow)
    items.sort(key=rank)
