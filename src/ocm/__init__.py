"""ocm: model-based control of pneumatic origami cylinder modules (OCMs).

SI units inside (m, N, Pa, rad, kg, s); human units only at the edges (CLI, plots,
config keys that say so). See docs/architecture.md for what lives where.
"""

__version__ = "0.1.0"

#: Bumped whenever a change alters the numbers the model produces; lookup tables
#: record it and refuse to load under another model version.
MODEL_VERSION = "1"
