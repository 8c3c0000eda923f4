"""Test-wide set-up. ``envs`` no longer picks MuJoCo's GL backend at import (no import-time side
effects), so the tests, which render offscreen without a display, pick EGL themselves."""

import os

if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"
