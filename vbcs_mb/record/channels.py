"""What a recording reads from the channel names: the unit of each quantity (and its factor from SI), the
actuators; the entities of the 30 Hz deck acceleration and its EN 1990 limits.

>>> actuator_names(["t", "act2.cmd", "act10.meas", "act2.target", "span1.mid.disp"])
['act2', 'act10']
"""

from __future__ import annotations

import re

# what engineers read: the plotted unit and its factor from the channel's SI unit (the .rrd holds plotted values)
QUANTITY = {"disp": ("mm", 1e3), "vel": ("mm/s", 1e3), "acc": ("m/s²", 1.0), "pitch": ("mrad", 1e3),
            "force": ("kN", 1e-3), "x": ("m", 1.0)}
ACC30, EN_LIMITS = "timeseries/midspan/acc30", "timeseries/midspan/en1990"  # deck acceleration, 30 Hz; its limits


def actuator_names(channel_names) -> list:
    """``act{a}`` of every ``act{a}.target|cmd|meas|force`` channel, in order of a."""
    found = {m.group(1) for n in channel_names if (m := re.fullmatch(r"(act\d+)\.(target|cmd|meas|force)", n))}
    return sorted(found, key=lambda s: int(s[3:]))
