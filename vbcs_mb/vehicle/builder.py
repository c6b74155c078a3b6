"""The vehicle builder: bodies, spring-dampers, wheel contacts and couplers.

A vehicle is data (a frozen :class:`Vehicle`) that both engines build from. The
hand-coded engine turns it into matrices (:mod:`vbcs_mb.vehicle.matrices`); the
multibody engine into Exudyn rigid bodies and spring-dampers. Nothing here knows
about either engine.

Geometry (planar, SI units): ``x`` runs along the track, positive in the direction
of travel; ``y`` is vertical, positive up. Every longitudinal position is measured
from the vehicle's reference, the front contact, so after :meth:`VehicleBuilder.build`
the front contact sits at ``x = 0`` and the others at ``x < 0``. A body's pitch
``theta`` is positive counter-clockwise (nose up), so a point ``l`` metres ahead of a
body centre moves vertically by ``y + l * theta``.

>>> b = VehicleBuilder()
>>> body = b.body("car1.body", car=1, mass=5750.0)
>>> c = b.contact("contact1", car=1, x=0.0)
>>> _ = b.spring_damper("car1.susp", top=body, bottom=c, k=1.595e6, c=0.0)
>>> v = b.build()
>>> [c.name for c in v.contacts], v.n_cars
(['contact1'], 1)
"""

from __future__ import annotations

import re
import warnings
import weakref
from collections import Counter
from dataclasses import dataclass, field

from ..errors import ModelError, VbcsWarning
from ..params import MAGNITUDE, unusable


@dataclass(frozen=True)
class Body:
    """A rigid body with vertical (bounce) and, if ``inertia > 0``, pitch freedom.

    ``x`` is the centre's position along the vehicle (m), ``height`` its height above
    the rail (m, for drawing and for the multibody model), ``size`` its drawn
    (length, height) in m. ``role`` is ``"body"`` or ``"bogie"`` (or any other label)
    and is used for channel names.
    """

    name: str
    car: int
    mass: float
    inertia: float = 0.0
    x: float = 0.0
    height: float = 1.0
    size: tuple = (1.0, 0.5)
    role: str = "body"

    @property
    def pitches(self) -> bool:
        return self.inertia > 0.0


@dataclass(frozen=True)
class Contact:
    """A wheel-rail (or tyre-road) contact point, massless, following the track.

    ``load`` is a dead load (N, pressing down) applied at the contact on top of the
    weight transmitted by the suspensions: the axle load of a moving force or the
    weight of an unsprung wheel.
    """

    name: str
    car: int
    x: float
    load: float = 0.0


@dataclass(frozen=True)
class SpringDamper:
    """A vertical linear spring-damper from a point on ``top`` to a point on ``bottom``.

    ``top`` is a body name; ``bottom`` a body or contact name; the offsets are the
    attachment points' longitudinal distances (m) from the bodies' centres (ignored
    for a contact). ``k`` in N/m, ``c`` in N s/m. Its extension ``e`` is the top
    point's vertical displacement minus the bottom point's; the force it carries in
    tension is ``k e + c de/dt``.
    """

    name: str
    top: str
    bottom: str
    k: float
    c: float = 0.0
    top_offset: float = 0.0
    bottom_offset: float = 0.0


@dataclass(frozen=True)
class Coupler:
    """A longitudinal spring-damper between two consecutive carriages (N/m, N s/m)."""

    name: str
    front_car: int
    rear_car: int
    k: float
    c: float = 0.0


@dataclass(frozen=True)
class Vehicle:
    """A validated vehicle description. Contacts are ordered front to back."""

    bodies: tuple
    contacts: tuple
    springs: tuple
    couplers: tuple = ()
    name: str = "vehicle"

    @property
    def n_cars(self) -> int:
        cars = {b.car for b in self.bodies} | {c.car for c in self.contacts}
        return len(cars)

    @property
    def length(self) -> float:
        """Distance from the front to the last contact (m)."""
        return 0.0 - min(c.x for c in self.contacts)

    def body(self, name: str) -> Body:
        return {b.name: b for b in self.bodies}[name]

    def car_mass(self, car: int) -> float:
        return sum(b.mass for b in self.bodies if b.car == car)

    def car_centre(self, car: int) -> float:
        """Mass-weighted centre of a carriage (m, along the vehicle)."""
        parts = [b for b in self.bodies if b.car == car]
        if not parts:
            xs = [c.x for c in self.contacts if c.car == car]
            return sum(xs) / len(xs)
        return sum(b.mass * b.x for b in parts) / sum(b.mass for b in parts)

    def without_car(self, car: int) -> tuple["Vehicle", "Vehicle"]:
        """Split off one carriage: (the rest, the carriage). Used by the hybrid layer.

        The rest keeps the removed carriage's contacts (as bare contacts, no load)
        so the numerical substructure still has coupling points there.
        """
        mine = {b.name for b in self.bodies if b.car == car}
        rest = Vehicle(
            bodies=tuple(b for b in self.bodies if b.car != car),
            contacts=tuple(Contact(c.name, c.car, c.x, 0.0) if c.car == car else c for c in self.contacts),
            springs=tuple(s for s in self.springs if s.top not in mine),
            couplers=tuple(k for k in self.couplers if car not in (k.front_car, k.rear_car)),
            name=self.name + f"-without-car{car}",
        )
        own = Vehicle(
            bodies=tuple(b for b in self.bodies if b.car == car),
            contacts=tuple(c for c in self.contacts if c.car == car),
            springs=tuple(s for s in self.springs if s.top in mine),
            name=self.name + f"-car{car}",
        )
        return rest, own


@dataclass
class VehicleBuilder:
    """Collects parts, then :meth:`build` checks and normalises them."""

    name: str = "vehicle"
    bodies: list = field(default_factory=list)
    contacts: list = field(default_factory=list)
    springs: list = field(default_factory=list)
    couplers: list = field(default_factory=list)

    def body(self, name, car, mass, inertia=0.0, x=0.0, height=1.0, size=(1.0, 0.5), role="body") -> str:
        size = tuple(float(v) for v in size)
        self.bodies.append(Body(name, int(car), float(mass), float(inertia), float(x), float(height), size, role))
        return name

    def contact(self, name, car, x, load=0.0) -> str:
        self.contacts.append(Contact(name, int(car), float(x), float(load)))
        return name

    def spring_damper(self, name, top, bottom, k, c=0.0, top_offset=0.0, bottom_offset=0.0) -> str:
        self.springs.append(SpringDamper(name, top, bottom, float(k), float(c), float(top_offset), float(bottom_offset)))
        return name

    def coupler(self, name, front_car, rear_car, k, c=0.0) -> str:
        self.couplers.append(Coupler(name, int(front_car), int(rear_car), float(k), float(c)))
        return name

    def build(self) -> Vehicle:
        """Validate, shift so the front contact is at x = 0, order contacts front to back.

        Contacts keep their names; presets name them ``contact{c}`` in front-to-back
        order already.
        """
        _check(self)
        _warn_pitchless(self)
        return self.build_checked()

    def build_checked(self) -> Vehicle:
        """:meth:`build` without its checks (done already): shift and order."""
        x0 = max(c.x for c in self.contacts)
        shift = lambda p: p.__class__(**{**p.__dict__, "x": p.x - x0})  # noqa: E731
        contacts = sorted((shift(c) for c in self.contacts), key=lambda c: -c.x)
        v = Vehicle(
            bodies=tuple(shift(b) for b in self.bodies),
            contacts=tuple(contacts),
            springs=tuple(self.springs),
            couplers=tuple(self.couplers),
            name=self.name,
        )
        _BUILT[id(v)] = v
        return v


#: the vehicles the builder made (checked and normalised), by identity, while they live: a model script's
#: ``b.build()`` is not checked and rebuilt a second time (a 16-car train: ~4 ms); a Vehicle cannot change
_BUILT: weakref.WeakValueDictionary = weakref.WeakValueDictionary()


def normalised(v: Vehicle) -> Vehicle:
    """``v`` checked and normalised as :meth:`VehicleBuilder.build` does it (every number usable, masses
    positive, parts connected, the front contact at x = 0, contacts front to back), whoever made it:
    a model script may return a ``Vehicle(...)`` it built by hand. ModelError says what is wrong.

    >>> v = Vehicle((Body("b", 1, 5750.0, x=12.0),), (Contact("c", 1, 12.0),), (SpringDamper("s", "b", "c", 1.6e6),))
    >>> normalised(v).contacts[0].x, normalised(v).bodies[0].x     # the contact at x = 12 m was a load at midspan
    (0.0, 0.0)
    """
    if _BUILT.get(id(v)) is v:  # the builder made it (checked, the front contact at 0, ordered): itself again
        return v
    name = v.name if isinstance(v.name, str) else "vehicle"
    b = VehicleBuilder(name)
    try:  # through the builder's own constructors: numbers as floats, cars as whole numbers
        for p in v.bodies:
            b.body(p.name, p.car, p.mass, p.inertia, p.x, p.height, p.size, p.role)
        for p in v.contacts:
            b.contact(p.name, p.car, p.x, p.load)
        for p in v.springs:
            b.spring_damper(p.name, p.top, p.bottom, p.k, p.c, p.top_offset, p.bottom_offset)
        for p in v.couplers:
            b.coupler(p.name, p.front_car, p.rear_car, p.k, p.c)
    except (TypeError, ValueError, AttributeError, OverflowError) as e:
        raise ModelError(f"vehicle '{name}': a part is not what the builder makes ({type(e).__name__}: {e})") from None
    _check(b)
    return b.build_checked()


def _check(b: VehicleBuilder) -> None:
    if not b.contacts:
        raise ModelError(f"vehicle '{b.name}' has no wheel contacts")
    for part in b.bodies + b.contacts + b.springs + b.couplers:
        kind = _KIND[type(part)]
        if not isinstance(part.name, str) or not _NAME.fullmatch(part.name):
            raise ModelError(f"{kind} {part.name!r}: a name needs letters, digits, '_', '.' or '-' only (it names "
                             "output channels)")
        for key, value in part.__dict__.items():
            if key != "size" and (not isinstance(value, float) or _usable(value)):
                continue  # the common case, without a call of unusable() (a train's parts: ~1600 numbers, twice)
            values = value if key == "size" else (value,)
            wrong = next((unusable(x) for x in values if isinstance(x, float) and unusable(x)), None)
            if wrong:
                raise ModelError(f"{kind} '{part.name}': {key} must be {wrong}, got {value}")
    names = [p.name for p in b.bodies + b.contacts + b.springs + b.couplers]
    seen = Counter(names)  # not names.count(n) for each name: quadratic in the parts (~4 ms for a 16-car train)
    dup = sorted({n for n in names if seen[n] > 1})
    if dup:
        raise ModelError(f"vehicle '{b.name}': duplicate part name '{dup[0]}'")
    bodies = {p.name: p for p in b.bodies}
    contacts = {p.name for p in b.contacts}
    cars = {p.car for p in b.bodies} | {p.car for p in b.contacts}
    if cars != set(range(1, len(cars) + 1)):
        raise ModelError(f"vehicle '{b.name}': cars must be numbered 1..N, got {sorted(cars)}")
    for p in b.bodies:
        if not p.mass > 0 or p.inertia < 0:
            raise ModelError(f"body '{p.name}': mass must be > 0 and inertia >= 0 (got {p.mass}, {p.inertia})")
    for s in b.springs:
        if s.top not in bodies:
            raise ModelError(f"spring-damper '{s.name}': top '{s.top}' is not a body")
        if s.bottom not in bodies and s.bottom not in contacts:
            raise ModelError(f"spring-damper '{s.name}': bottom '{s.bottom}' is neither a body nor a contact")
        if s.k < 0 or s.c < 0:
            raise ModelError(f"spring-damper '{s.name}': k and c must be >= 0")
        for end, off in ((s.top, s.top_offset), (s.bottom, s.bottom_offset)):
            if end in bodies and off != 0.0 and not bodies[end].pitches:
                raise ModelError(
                    f"spring-damper '{s.name}' attaches {off} m off the centre of '{end}', which has no pitch inertia"
                )
    for k in b.couplers:
        if {k.front_car, k.rear_car} - cars:
            raise ModelError(f"coupler '{k.name}' joins a car that does not exist")
    held = {s.top for s in b.springs} | {s.bottom for s in b.springs}
    loose = [p.name for p in b.bodies if p.name not in held]
    if loose:
        raise ModelError(f"body '{loose[0]}' is attached to nothing")


def _usable(x: float) -> bool:
    """``unusable(x) is None`` for a float, as one comparison chain: finite, of magnitude at most MAGNITUDE, and 0
    or at least 1 / MAGNITUDE (NaN fails every comparison).

    >>> [_usable(x) for x in (0.0, -0.0, 1e30, -1e-30, 2e30, 1e-31, float("nan"), float("inf"))]
    [True, True, True, True, False, False, False, False]
    """
    return -MAGNITUDE <= x <= MAGNITUDE and (x == 0 or abs(x) >= _TINY)


_TINY = 1 / MAGNITUDE  # the bound params.unusable compares with, computed as it computes it
_NAME = re.compile(r"[A-Za-z0-9_.\-]+")
_KIND = {Body: "body", Contact: "contact", SpringDamper: "spring-damper", Coupler: "coupler"}


def _warn_pitchless(b: VehicleBuilder) -> None:
    """Warn when a body that cannot pitch is held at points at different x: nothing models its pitch.

    Such a body (inertia 0) only bounces, as if its pitch inertia were infinite: a car body
    on two bogies or two axles at +-4 m then neither pitches nor shares its load by the lever
    rule the way the real one does. Give it ``inertia=`` to let it pitch.
    """
    bodies = {p.name: p.x for p in b.bodies}
    where = bodies | {c.name: c.x for c in b.contacts}

    def other_end(s, name):  # x of the spring's far end, as the script gave it
        if s.top == name:
            return where[s.bottom] + (s.bottom_offset if s.bottom in bodies else 0.0)
        return where[s.top] + s.top_offset

    for body in (p for p in b.bodies if not p.pitches):
        xs = sorted({round(other_end(s, body.name), 9) for s in b.springs if body.name in (s.top, s.bottom)})
        if len(xs) > 1:
            warnings.warn(VbcsWarning(
                f"vehicle '{b.name}': body '{body.name}' has no pitch inertia but is held at x = "
                f"{', '.join(f'{x:g}' for x in xs)} m: it only bounces, as if it could not pitch; give it inertia= "
                "to model its pitch"), stacklevel=3)
