"""What a recording reads from the channel names: the unit of each quantity, the actuators.

>>> actuator_names(["t", "act2.cmd", "act10.meas", "act2.target", "span1.mid.disp"])
['act2', 'act10']
"""

from __future__ import annotations

import re

QUANTITY = {"disp": "m", "vel": "m/s", "acc": "m/s^2", "pitch": "rad", "force": "N", "x": "m"}


def actuator_names(channel_names) -> list:
    """``act{a}`` of every ``act{a}.target|cmd|meas|force`` channel, in order of a."""
    found = {m.group(1) for n in channel_names if (m := re.fullmatch(r"(act\d+)\.(target|cmd|meas|force)", n))}
    return sorted(found, key=lambda s: int(s[3:]))
