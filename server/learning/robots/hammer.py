"""The hammer the ``*_hammer`` scenes hold: a 16 oz claw hammer as two solid cylinders.

The head is a solid steel cylinder (7850 kg/m^3) 0.10 m long whose radius follows from its
16 oz; the handle is hickory (720 kg/m^3), 28 mm across, 0.25 m from the grip to the head's
axis. The inertias are those of solid cylinders about their centres (axial m r^2 / 2,
transverse m (3 r^2 + h^2) / 12); the claw, the eye and the handle's taper are left out. The
controller is never told any of this: the torque primitive has to learn it.
Sources and why: docs/decisions/hammer-and-table.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from server.learning.validation import positive

STEEL_DENSITY_KG_M3 = 7850.0
HICKORY_DENSITY_KG_M3 = 720.0
OUNCE_KG = 0.028349523125


@dataclass(frozen=True)
class Cylinder:
    """A solid cylinder: ``mass_kg``, ``radius_m``, ``length_m`` (along its axis)."""

    mass_kg: float
    radius_m: float
    length_m: float

    def __post_init__(self) -> None:
        for name in ("mass_kg", "radius_m", "length_m"):
            positive(name, getattr(self, name))

    @property
    def axial_inertia_kg_m2(self) -> float:
        """About its axis, through the centre: m r^2 / 2 [kg m^2]."""
        return self.mass_kg * self.radius_m**2 / 2.0

    @property
    def transverse_inertia_kg_m2(self) -> float:
        """About a diameter through the centre: m (3 r^2 + h^2) / 12 [kg m^2]."""
        return self.mass_kg * (3.0 * self.radius_m**2 + self.length_m**2) / 12.0

    @property
    def diag_inertia_kg_m2(self) -> tuple[float, float, float]:
        """(transverse, transverse, axial): the principal inertia with the axis as z."""
        t = self.transverse_inertia_kg_m2
        return (t, t, self.axial_inertia_kg_m2)


def cylinder_of_density(density_kg_m3: float, radius_m: float, length_m: float) -> Cylinder:
    mass = density_kg_m3 * math.pi * radius_m**2 * length_m
    return Cylinder(mass, radius_m, length_m)


def cylinder_of_mass(mass_kg: float, density_kg_m3: float, length_m: float) -> Cylinder:
    radius = math.sqrt(mass_kg / (density_kg_m3 * math.pi * length_m))
    return Cylinder(mass_kg, radius, length_m)


@dataclass(frozen=True)
class Hammer:
    """``head`` (its axis is the striking direction; the face is one end) and ``handle``
    (from the grip to the head's axis)."""

    head: Cylinder
    handle: Cylinder

    @property
    def mass_kg(self) -> float:
        return self.head.mass_kg + self.handle.mass_kg


#: 16 oz steel head 0.10 m long (radius 13.6 mm); hickory handle 0.25 m x 28 mm (0.111 kg).
HAMMER_16OZ = Hammer(
    head=cylinder_of_mass(16.0 * OUNCE_KG, STEEL_DENSITY_KG_M3, 0.10),
    handle=cylinder_of_density(HICKORY_DENSITY_KG_M3, 0.014, 0.25),
)
