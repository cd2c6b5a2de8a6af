"""sim: everything that touches MuJoCo, dm_control, pinocchio and trimesh.

The simulator renders nothing on screen: dm_control's OpenGL backend is switched off unless the
user chose one, so headless machines import it without display warnings.
"""

import os

os.environ.setdefault("MUJOCO_GL", "disable")
