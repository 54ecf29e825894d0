"""The parts library: one file per kind, all derived from :class:`Part`."""

from __future__ import annotations

from .aerofoil import Aerofoil as Aerofoil
from .bowl import Bowl as Bowl
from .cfrp_plate import CFRPPlate as CFRPPlate
from .holed_plate import HoledPlate as HoledPlate
from .part import Decorations as Decorations
from .part import Defect as Defect
from .part import DefectSpec as DefectSpec
from .part import HoleSpec as HoleSpec
from .part import MarkerSpec as MarkerSpec
from .part import Part as Part
from .part import Patch as Patch
from .part import PatchSpec as PatchSpec
from .sphere import Sphere as Sphere
from .wigley_hull import WigleyHull as WigleyHull

PART_KINDS: dict[str, type[Part]] = {
    cls.kind: cls for cls in (WigleyHull, Aerofoil, HoledPlate, Bowl, Sphere, CFRPPlate)
}
"""Scene ``part.kind`` → part class; each class has a pydantic ``Params`` model."""
