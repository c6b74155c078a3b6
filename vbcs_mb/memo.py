"""``@by_identity``: a function of immutable objects remembered for the last few objects it was given.

A verified run builds the engine at h, h/2, h/4 from one set-up (the same ``Vehicle`` and
``BridgeSpec`` objects, frozen dataclasses); what a build derives from them alone (the vehicle's
matrices, the modal cut-off) is the same every time. Such objects hold numpy arrays, so they do not
hash; the same object (``is``) is the same value. The result is kept with the objects it was made
from (so their ids stay theirs while remembered); other arguments are compared by ``==``.

>>> calls = []
>>> @by_identity
... def area(box, scale=1.0):
...     calls.append(box)
...     return box[0] * box[1] * scale
>>> b = (2.0, 3.0)
>>> area(b), area(b), area(b, 2.0), len(calls)
(6.0, 6.0, 12.0, 2)
"""

from __future__ import annotations

import functools

KEEP = 4


def by_identity(fn=None, keep: int = KEEP):
    """``fn(*objects)`` remembered for the ``keep`` latest argument lists (objects by identity, the rest by
    equality). Only for functions of objects that never change (frozen dataclasses, tuples); the result is
    shared, so it must not be changed either."""
    if fn is None:
        return lambda f: by_identity(f, keep)
    seen: list = []  # (args, kwargs, result), newest first

    def same(a, b):
        return a is b or (isinstance(a, (int, float, str, bool, type(None))) and type(a) is type(b) and a == b)

    @functools.wraps(fn)
    def remembered(*args, **kwargs):
        for i, (a, k, r) in enumerate(seen):
            if len(a) == len(args) and k.keys() == kwargs.keys() and all(map(same, a, args)) \
                    and all(same(k[n], kwargs[n]) for n in k):
                if i:
                    seen.insert(0, seen.pop(i))
                return r
        r = fn(*args, **kwargs)
        seen.insert(0, (args, kwargs, r))
        del seen[keep:]
        return r

    remembered.forget = seen.clear
    return remembered
