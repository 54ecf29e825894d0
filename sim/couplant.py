"""The couplant film under the CW probe's UT beam, from the actual probe pose and contact.

What the front-wall gate measures as the probe offset: the probe face is a rigid
25 × 25 mm plane at the tcp orientation; rays along tool z from a grid over the face and
from each beam ray footprint point find the gap ``g(x)`` between the face plane and the
true mesh. The face rests on its lowest points, so the film at a beam point is
``g(x) − min_face g`` (this carries the real tilt of the face against the true surface,
≈ ½·w·tan θ at the centre, and the surface curvature under the face), plus the gel layer
squeezed by the contact force ``h₀ + c_F·(F_ref − F_n)``, plus the surface roughness
``r(x)`` (a seeded, stationary random field, RMS ``roughness_rms_m``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backend.core.arrays import F64
from backend.core.transforms import invert_T, transform_points
from backend.robot import ToolCalibration

from .world import World


@dataclass(frozen=True)
class CouplantModel:
    """Parameters of the couplant film (see the module docstring), SI.

    Attributes:
        gel_film_m: Gel layer under the face at the reference force [m].
        per_newton_m: Thinning of the gel layer per newton above the reference [m/N].
        min_gel_m: Thinnest gel layer [m].
        reference_force_n: Reference force [N].
        roughness_rms_m: RMS height of the surface roughness field [m].
        roughness_wavelengths_m: (shortest, longest) wavelength of the roughness [m].
        roughness_waves: Plane waves summed into the roughness field.
        face_grid: Gap samples per side of the face (edges included).
        lookback_m: Rays start this far behind the tcp plane [m].
        seed: Seed of the roughness field.
    """

    gel_film_m: float = 0.10e-3
    per_newton_m: float = 2e-6
    min_gel_m: float = 0.02e-3
    reference_force_n: float = 50.0
    roughness_rms_m: float = 20e-6
    roughness_wavelengths_m: tuple[float, float] = (0.002, 0.02)
    roughness_waves: int = 32
    face_grid: int = 7
    lookback_m: float = 0.03
    seed: int = 0


class CouplantFilm:
    """The couplant film under beam points for a probe pose (see the module docstring).

    Args:
        world: The built scene (ray caster).
        station: Station index (base frame).
        tool: Tool calibration (face size).
        model: Film parameters.
    """

    def __init__(self, world: World, station: int, tool: ToolCalibration, model: CouplantModel):
        self.world = world
        self.model = model
        self.T_cell_base = world.T_cell_base[station]
        half = 0.5 * np.asarray(tool.probe_face_size, dtype=np.float64)
        g = model.face_grid
        A, B = np.meshgrid(np.linspace(-half[0], half[0], g), np.linspace(-half[1], half[1], g))
        self.face_tcp = np.column_stack([A.ravel(), B.ravel(), np.zeros(A.size)])
        rng = np.random.default_rng(model.seed)
        n = model.roughness_waves
        lo, hi = model.roughness_wavelengths_m
        lam = np.exp(rng.uniform(np.log(lo), np.log(hi), n))
        d = rng.normal(size=(n, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        self._k = d * (2.0 * np.pi / lam)[:, None]
        self._phase = rng.uniform(0.0, 2.0 * np.pi, n)
        # Equal power per wave: RMS of Σ a·sin = a·√(n/2).
        self._amp = model.roughness_rms_m / np.sqrt(n / 2.0)

    def roughness_m(self, points_base: F64) -> F64:
        """Roughness height (N,) [m] of the surface at points (N, 3) (zero mean)."""
        p = np.asarray(points_base, dtype=np.float64).reshape(-1, 3)
        return np.asarray(self._amp * np.sin(p @ self._k.T + self._phase).sum(axis=1))

    def gaps_m(self, T_base_tcp: F64, points_tcp: F64) -> F64:
        """Gap (N,) [m] along tool z from the tcp plane to the true part at tcp-frame
        points (N, 3) (z ignored); inf where the ray misses the part."""
        R, p = T_base_tcp[:3, :3], T_base_tcp[:3, 3]
        z = R[:, 2]
        lb = self.model.lookback_m
        o = points_tcp[:, :2] @ R[:, :2].T + (p - lb * z)
        Rc, tc = self.T_cell_base[:3, :3], self.T_cell_base[:3, 3]
        d = np.broadcast_to(z @ Rc.T, o.shape)
        hits = self.world.cast(o @ Rc.T + tc, np.ascontiguousarray(d))
        return np.where((hits.geometry == 0) & np.isfinite(hits.t), hits.t - lb, np.inf)

    def film_m(
        self, T_base_tcp: F64, beam_points_base: F64, force_n: float, in_contact: bool
    ) -> F64:
        """Film thickness (K,) [m] under beam points (K, 3) for a tcp pose (4, 4).

        Args:
            T_base_tcp: Probe pose.
            beam_points_base: Beam footprint points in the tcp plane (base frame).
            force_n: Contact normal force [N].
            in_contact: The face touches the part (else an air gap: no coupling).
        """
        m = self.model
        T_tcp_base = invert_T(T_base_tcp)
        beam_tcp = transform_points(T_tcp_base, beam_points_base)
        g = self.gaps_m(T_base_tcp, np.concatenate([self.face_tcp, beam_tcp]))
        nf = len(self.face_tcp)
        g_face, g_beam = g[:nf], g[nf:]
        seat = float(np.min(g_face)) if np.isfinite(g_face).any() else 0.0
        gel = max(m.gel_film_m + m.per_newton_m * (m.reference_force_n - force_n), m.min_gel_m)
        film = g_beam - seat + gel + self.roughness_m(beam_points_base)
        if not in_contact:
            film = film + 0.005
        film = np.where(np.isfinite(film), film, 0.005)
        return np.asarray(np.maximum(film, 5e-6), dtype=np.float64)


__all__ = ["CouplantFilm", "CouplantModel"]
