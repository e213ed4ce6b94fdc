"""uavloc's simulation: the flight system and the harness (docs/architecture.md)."""

import os

# PyOpenGL picks its platform once, on its first import, from PYOPENGL_PLATFORM: headless EGL here (no X
# display on these machines). Set before any module of ours, or one they import, can import OpenGL.
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
