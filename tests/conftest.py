"""Shared test set-up: a non-interactive matplotlib backend; hypothesis without wall-clock
verdicts (no per-example deadline, no too-slow health check: on a loaded machine a
paused process is not a slow test)."""

import matplotlib
from hypothesis import HealthCheck, settings

matplotlib.use("Agg")

settings.register_profile("ocm", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("ocm")
