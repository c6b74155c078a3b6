"""The names the hybrid test's choices go by, in one place: the scenario schema, the command line's
help, the tables and the compensator factory (:data:`vbcs_mb.hybrid.control.COMPENSATORS`) read them
from here (standard library only, so the schema and ``--help`` stay light)."""

COMPENSATIONS = ("none", "polynomial", "inverse", "adaptive")  # the delay compensators, the tables' column order
BAND_LIMITED = ("polynomial", "inverse")  # those that hybrid.compensation_band_hz band-limits
