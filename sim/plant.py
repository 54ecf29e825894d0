"""How honest the simulated cell is: the plant imperfections a real UR10e cell has.

:class:`PlantModel` lists them; :data:`IDEAL` is the simulator as it always was (commands
act in the next period, exact timestamps and encoders, F/T white noise σ 0.05 N, the tool,
lasers and camera exactly where the calibration says) and :data:`HONEST` a UR10e cell as
specified (docs/physics.md, "The honest plant", gives each figure's source):

* F/T: the built-in sensor's precision (±5.0 N, ±0.2 N·m) read as a 3σ band of white
  noise; the rest of its accuracy (±5.5 N, ±0.5 N·m) is a per-run bias, which the zeroing
  before contact removes (``ft_bias_*`` = 0 in :data:`HONEST`: the controller holds forces
  relative to the sensor zeroed in free space), leaving a slow random-walk drift.
* RTDE: commands act 1–3 control periods after they are sent (drawn once per run), and the
  reported timestamps jitter by a few hundred µs.
* Joint encoders: white noise on the reported joint positions.
* Mounts: the true laser mounts and tcp (:func:`sim.lasers.true_laser_tool`) and camera
  mount (:class:`sim.capture.CaptureErrors`) off the nominal calibration, which the backend
  keeps: by a calibration's residual in :data:`HONEST`, by a bolted-on tool's error in
  :data:`UNCALIBRATED`.

Every element draws from its own generator seeded from the cell's seed and a fixed tag, so
the ideal plant's streams are untouched and an honest run is a pure function of its seed.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from .capture import CaptureErrors
from .errors import SceneError


@dataclass(frozen=True)
class PlantModel:
    """The imperfections of a simulated cell (each zero in :data:`IDEAL`).

    Attributes:
        ft_sigma_force_n: F/T force white noise 1σ per axis [N].
        ft_sigma_torque_nm: F/T torque white noise 1σ per axis [N·m].
        ft_bias_force_n: 1σ of the per-run force bias left after zeroing [N].
        ft_bias_torque_nm: 1σ of the per-run torque bias left after zeroing [N·m].
        ft_drift_force_n_rt_s: Force drift random-walk intensity [N/√s].
        ft_drift_torque_nm_rt_s: Torque drift random-walk intensity [N·m/√s].
        latency_periods: (min, max) control periods between a command and the period it
            acts in [-]; one value drawn per run, uniformly.
        timestamp_jitter_s: 1σ of the reported control period [s].
        encoder_sigma_rad: Joint encoder noise 1σ [rad].
        laser_mount_m: Offset of each true laser mount from the nominal one [m].
        laser_mount_rad: Rotation of each true laser mount from the nominal one [rad].
        tcp_m: Offset of the true tcp along the tool axis (±, drawn) [m].
        depth_scale_sigma: σ of the camera's per-capture depth-scale bias [-].
        camera_mount_m: Offset of the true camera mount [m].
        camera_mount_rad: Rotation of the true camera mount [rad].
    """

    ft_sigma_force_n: float = 0.05
    ft_sigma_torque_nm: float = 0.002
    ft_bias_force_n: float = 0.0
    ft_bias_torque_nm: float = 0.0
    ft_drift_force_n_rt_s: float = 0.0
    ft_drift_torque_nm_rt_s: float = 0.0
    latency_periods: tuple[int, int] = (0, 0)
    timestamp_jitter_s: float = 0.0
    encoder_sigma_rad: float = 0.0
    laser_mount_m: float = 0.0
    laser_mount_rad: float = 0.0
    tcp_m: float = 0.0
    depth_scale_sigma: float = 0.0
    camera_mount_m: float = 0.0
    camera_mount_rad: float = 0.0

    def __post_init__(self) -> None:
        lo, hi = self.latency_periods
        if not 0 <= lo <= hi:
            raise SceneError(
                f"latency_periods must be 0 ≤ min ≤ max, got {self.latency_periods}",
                field="latency_periods",
            )
        values = [v for k, v in vars(self).items() if k != "latency_periods"]
        if any(not (float(v) >= 0.0 and np.isfinite(v)) for v in values):
            raise SceneError("plant figures must be finite and ≥ 0", field="plant")

    @property
    def mounts_exact(self) -> bool:
        """True when the lasers and tcp are where the nominal calibration says."""
        return self.laser_mount_m == self.laser_mount_rad == self.tcp_m == 0.0

    def capture_errors(self) -> CaptureErrors:
        """The camera's calibration errors (for ``sim.capture.capture_station(errors=)``)."""
        return CaptureErrors(
            depth_scale_sigma=self.depth_scale_sigma,
            mount_m=self.camera_mount_m,
            mount_rad=self.camera_mount_rad,
        )

    def draw_latency(self, seed: int) -> int:
        """The run's command latency [periods], drawn from ``seed``."""
        lo, hi = self.latency_periods
        if lo == hi:
            return lo
        return int(np.random.default_rng([seed, 0x4C4154]).integers(lo, hi + 1))


IDEAL = PlantModel()
"""Today's simulator exactly (the acceptance tests' figures were measured on it)."""

_PRECISION_TO_SIGMA = 1.0 / 3.0
"""A datasheet ± precision read as a 3σ band."""

HONEST = PlantModel(
    ft_sigma_force_n=5.0 * _PRECISION_TO_SIGMA,
    ft_sigma_torque_nm=0.2 * _PRECISION_TO_SIGMA,
    ft_bias_force_n=0.0,
    ft_bias_torque_nm=0.0,
    ft_drift_force_n_rt_s=0.05,
    ft_drift_torque_nm_rt_s=0.005,
    latency_periods=(1, 3),
    timestamp_jitter_s=200e-6,
    encoder_sigma_rad=1e-5,
    laser_mount_m=0.0002,
    laser_mount_rad=float(np.radians(0.1)),
    tcp_m=0.0002,
    depth_scale_sigma=0.005,
    camera_mount_m=0.001,
    camera_mount_rad=float(np.radians(0.2)),
)
"""A calibrated UR10e cell as specified (figures and sources: docs/physics.md, "The honest
plant"): the lasers and tcp off by what the laser calibration leaves (0.2 mm, 0.1°), the
camera by an ordinary hand-eye calibration (:data:`sim.capture.REALISTIC`)."""

UNCALIBRATED = replace(
    HONEST, laser_mount_m=0.002, laser_mount_rad=float(np.radians(0.7)), tcp_m=0.002
)
""":data:`HONEST` before the laser and tcp calibration: the mounts off by the defaults of
:func:`sim.lasers.true_laser_tool` (2 mm, 0.7°, a 2 mm longer or shorter probe)."""

#: Per-run accuracy residual sqrt(accuracy² − precision²) [N, N·m] of the datasheet, as 3σ:
#: the bias a sensor that is *not* zeroed before contact would carry.
UNZEROED_BIAS = (
    float(np.sqrt(5.5**2 - 5.0**2)) * _PRECISION_TO_SIGMA,
    float(np.sqrt(0.5**2 - 0.2**2)) * _PRECISION_TO_SIGMA,
)

PlantName = Literal["ideal", "honest", "uncalibrated"]
PLANTS: dict[str, PlantModel] = {"ideal": IDEAL, "honest": HONEST, "uncalibrated": UNCALIBRATED}
"""Named plants (``build_cell(plant=)``)."""


def resolve_plant(plant: PlantModel | str) -> PlantModel:
    """A plant model from itself or its name (``"ideal"``, ``"honest"``)."""
    if isinstance(plant, PlantModel):
        return plant
    if plant not in PLANTS:
        raise SceneError(f"plant must be one of {sorted(PLANTS)}, got {plant!r}", field="plant")
    return PLANTS[plant]


__all__ = [
    "HONEST",
    "IDEAL",
    "PLANTS",
    "UNCALIBRATED",
    "UNZEROED_BIAS",
    "PlantModel",
    "PlantName",
    "resolve_plant",
]
