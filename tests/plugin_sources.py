"""Plug-in estimator sources the tests install as a user's module (the ``user_plugin`` fixture)."""

# A plug-in that crashes on its third update; CRASH is the statement that fails there, on line CRASH_LINE.
CRASHY = """\
class Crashy:
    def __init__(self):
        self.n = 0

    def update(self, obs):
        self.n += 1
        if self.n == 3:
            {crash}

    def estimate(self, t_s):
        return None

    def reset(self):
        self.n = 0
"""
CRASH_LINE = 1 + CRASHY.splitlines().index("            {crash}")
