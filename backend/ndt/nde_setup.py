"""The Open NDE 4.3.0 JSON documents of a scan: ``/Properties`` and ``/Public/Setup``.

One group (id 0, ``UT``) holds every public dataset; its processes are

* 0 ``ultrasonicConventional`` (Hardware): pulse-echo, normal incidence, the probe's RF
  A-scans (``AScanAmplitude`` + ``AScanStatus``);
* 1 gates (Software), interface-triggered on gate I (the front-wall echo), as the
  reconstruction's UT maps apply them (``backend.reconstruction.ut_maps``): A the defect gate
  (front wall + guard … median back wall − guard, ``MaximumPeak``), B the back wall
  (``MaximumPeak``), C the first echo above half the median back-wall amplitude
  (``FirstPeak``, its time after the front wall). Their ``CScanPeak``/``CScanTime`` and one
  ``CScanStatus`` each are the scan directory's ``cscan_amplitude``, ``cscan_backwall`` and
  ``cscan_tof`` images.

Units as the format has them: SI (m, s, m/s, kg/m³, Hz), angles in degrees, gate thresholds
and amplitudes in percent of one full scale shared by A-scans and C-scan peaks.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from typing import Any, NamedTuple

from backend import __version__

from .nde_gates import GateLayout, GateSettings, gates_document

FORMAT_VERSION = "4.3.0"
GROUP_PATH = "/Public/Groups/0/Datasets"
CSCAN_LAYERS = (
    ("amplitude", "CScanPeak", 1, "MaximumPeak"),
    ("backwall", "CScanPeak", 2, "MaximumPeak"),
    ("tof", "CScanTime", 3, "FirstPeak"),
)
"""Scan-directory layer, data class, gate id and gate detection of each public C-scan; the
C-scan of layer k is dataset 2 + 2k, its status dataset 3 + 2k."""


def dataset_path(dataset_id: int, data_class: str) -> str:
    """HDF5 path of dataset ``dataset_id`` of group 0 (``/Public/Groups/0/Datasets/2-CScanPeak``)."""
    return f"{GROUP_PATH}/{dataset_id}-{data_class}"


@dataclass(frozen=True)
class NdeSpecimen:
    """The inspected laminate, described to the Setup as a plate under the scanned patch.

    Attributes:
        name: Material name.
        velocity_m_s: Longitudinal velocity [m/s] (default: the project's CFRP laminate).
        shear_velocity_m_s: Transverse velocity [m/s]; the schema needs one, a 0° longitudinal
            inspection does not use it.
        density_kg_m3: Density [kg/m³].
        thickness_m: Laminate thickness [m]; None = measured from the scan,
            ``velocity · median back-wall Δt / 2``.
    """

    name: str = "CFRP"
    velocity_m_s: float = 2950.0
    shear_velocity_m_s: float = 1500.0
    density_kg_m3: float = 1550.0
    thickness_m: float | None = None


@dataclass(frozen=True)
class NdeProbe:
    """The UT probe and its delay path.

    Attributes:
        model: Probe model written to the Setup.
        face_m: (length along tcp x, width along tcp y) of the probe face [m]; None = the
            ``probe.face_size`` of the tool calibration ``tool``.
        tool: Built-in tool name or calibration file (``backend/robot/tools``).
        delay_path_m: Water-equivalent delay line in front of the element [m]; its round trip
            is the process's ``wedgeDelay``.
        couplant_velocity_m_s: Velocity in the delay line and couplant [m/s].
    """

    model: str = "cw_probe"
    face_m: tuple[float, float] | None = None
    tool: str = "cw_probe"
    delay_path_m: float = 0.010
    couplant_velocity_m_s: float = 1480.0

    def face(self) -> tuple[float, float]:
        """The face (length, width) [m], read from the tool calibration when not given."""
        if self.face_m is not None:
            return self.face_m
        from backend.robot import load_tool_calibration

        size = load_tool_calibration(self.tool).probe_face_size
        return float(size[0]), float(size[1])


class GridAxes(NamedTuple):
    """The (U, V) grid of the export: U = map x (cell column), V = map y (cell row).

    Attributes:
        offset_m: (2,) lower corner (u0, v0) of cell (0, 0) [m].
        cell_m: Cell edge [m].
        shape: (U, V) number of cells.
    """

    offset_m: tuple[float, float]
    cell_m: float
    shape: tuple[int, int]

    def dimensions(self) -> list[dict[str, Any]]:
        return [
            {
                "axis": axis,
                "offset": self.offset_m[k],
                "quantity": self.shape[k],
                "resolution": self.cell_m,
                "unit": "Meter",
            }
            for k, axis in enumerate(("UCoordinate", "VCoordinate"))
        ]


def properties_document(created: datetime) -> dict[str, Any]:
    """The ``/Properties`` JSON (Properties-Schema-4.3.0): file identity and the UT method."""
    return {
        "$schema": f"./Properties-Schema-{FORMAT_VERSION}.json",
        "file": {
            "createdByAppName": "hullscan",
            "createdByAppVersion": __version__,
            "creationDate": created.isoformat(timespec="seconds"),
            "formatVersion": FORMAT_VERSION,
            "description": "Robotic contact UT scan (hullscan scan directory export)",
        },
        "methods": ["UT"],
    }


def _datasets(grid: GridAxes, n_samples: int, fs: float, full_scale: float) -> list[Any]:
    uv = grid.dimensions()
    ultrasound = {"axis": "Ultrasound", "offset": 0.0, "quantity": n_samples, "resolution": 1 / fs}
    status = {"unit": "Bitfield", "hasData": 1}
    out: list[dict[str, Any]] = [
        {
            "id": 0,
            "name": "RF A-scans",
            "dataClass": "AScanAmplitude",
            "storageMode": "Paintbrush",
            "dataTransformations": [{"processId": 0}],
            "dataValue": {
                "min": -full_scale,
                "max": full_scale,
                "unitMin": -100.0,
                "unitMax": 100.0,
                "unit": "Percent",
            },
            "path": dataset_path(0, "AScanAmplitude"),
            "dimensions": [*uv, ultrasound],
        },
        {
            "id": 1,
            "name": "A-scan status",
            "dataClass": "AScanStatus",
            "storageMode": "Paintbrush",
            "dataTransformations": [{"processId": 0}],
            "dataValue": status,
            "path": dataset_path(1, "AScanStatus"),
            "dimensions": uv,
        },
    ]
    record = n_samples / fs
    for k, (layer, data_class, _gid, _det) in enumerate(CSCAN_LAYERS):
        value: dict[str, Any] = (
            {"min": 0.0, "max": record, "unitMin": 0.0, "unitMax": record, "unit": "Seconds"}
            if data_class == "CScanTime"
            else {
                "min": 0.0,
                "max": full_scale,
                "unitMin": 0.0,
                "unitMax": 100.0,
                "unit": "Percent",
            }
        )
        for did, cls, dv, name in (
            (2 + 2 * k, data_class, value, f"C-scan {layer}"),
            (3 + 2 * k, "CScanStatus", status, f"C-scan {layer} status"),
        ):
            out.append(
                {
                    "id": did,
                    "name": name,
                    "dataClass": cls,
                    "storageMode": "Paintbrush",
                    "dataTransformations": [{"processId": 1}],
                    "dataValue": dv,
                    "path": dataset_path(did, cls),
                    "dimensions": uv,
                }
            )
    return out


def setup_document(
    *,
    grid: GridAxes,
    n_samples: int,
    sample_rate_hz: float,
    frequency_hz: float,
    acquisition_rate_hz: float,
    full_scale: float,
    layout: GateLayout,
    specimen: NdeSpecimen,
    thickness_m: float,
    probe: NdeProbe,
    gates: GateSettings,
) -> dict[str, Any]:
    """The ``/Public/Setup`` JSON (Setup-Schema-4.3.0) of one scan.

    Args:
        grid: The (U, V) grid.
        n_samples: Samples per A-scan.
        sample_rate_hz: Digitiser rate [Hz].
        frequency_hz: Probe centre frequency [Hz].
        acquisition_rate_hz: Median firing rate [Hz].
        full_scale: Amplitude of 100 % (the A-scans' and C-scan peaks' unit).
        layout: Gate positions.
        specimen: Material.
        thickness_m: Plate thickness [m] (the specimen's, or measured).
        probe: Probe and delay path.
        gates: Gate rules.
    """
    length, width = probe.face()
    outputs = []
    for k, (_layer, data_class, gid, detection) in enumerate(CSCAN_LAYERS):
        outputs.append(
            {
                "id": 2 * k,
                "datasetId": 2 + 2 * k,
                "dataClass": data_class,
                "parameters": {"gateId": gid, "gateDetection": detection},
            }
        )
        outputs.append(
            {
                "id": 2 * k + 1,
                "datasetId": 3 + 2 * k,
                "dataClass": "CScanStatus",
                "parameters": {"gateId": gid},
            }
        )
    ut_process = {
        "id": 0,
        "inputs": [],
        "outputs": [
            {"id": 0, "datasetId": 0, "dataClass": "AScanAmplitude"},
            {"id": 1, "datasetId": 1, "dataClass": "AScanStatus"},
        ],
        "dataMappingId": 0,
        "implementation": "Hardware",
        "ultrasonicConventional": {
            "pulseEcho": {"probeId": 0},
            "waveMode": "Longitudinal",
            "velocity": specimen.velocity_m_s,
            "wedgeDelay": 2.0 * probe.delay_path_m / probe.couplant_velocity_m_s,
            "rectification": "None",
            "ascanSynchroMode": "Pulse",
            "ultrasoundMode": "Time",
            "digitizingFrequency": sample_rate_hz,
            "beams": [
                {
                    "id": 0,
                    "refractedAngle": 0.0,
                    "ascanStart": 0.0,
                    "ascanLength": n_samples / sample_rate_hz,
                }
            ],
        },
    }
    gate_process = {
        "id": 1,
        "inputs": [{"processId": 0}],
        "outputs": outputs,
        "implementation": "Software",
        "ultrasonicGates": gates_document(layout, gates, full_scale),
    }
    zero = {"primaryOffset": 0.0, "secondaryOffset": 0.0, "tertiaryOffset": 0.0}
    return {
        "$schema": f"./Setup-Schema-{FORMAT_VERSION}.json",
        "version": FORMAT_VERSION,
        "scenario": "General Mapping",
        "groups": [
            {
                "id": 0,
                "name": "UT",
                "datasets": _datasets(grid, n_samples, sample_rate_hz, full_scale),
                "processes": [ut_process, gate_process],
            }
        ],
        "acquisitionUnits": [
            {
                "id": 0,
                "platform": "hullscan",
                "model": "UltrasonicProbe",
                "name": "robot-triggered UT channel",
                "acquisitionRate": acquisition_rate_hz,
            }
        ],
        "dataMappings": [
            {
                "id": 0,
                "specimenId": 0,
                "surfaceId": 0,
                "discreteGrid": {
                    "scanPattern": "RasterScan",
                    "uCoordinateOrientation": "Length",
                    "dimensions": grid.dimensions(),
                },
            }
        ],
        "specimens": [
            {
                "id": 0,
                "plateGeometry": {
                    "length": grid.shape[0] * grid.cell_m,
                    "width": grid.shape[1] * grid.cell_m,
                    "thickness": thickness_m,
                    "material": {
                        "name": specimen.name,
                        "longitudinalWave": {"nominalVelocity": specimen.velocity_m_s},
                        "transversalVerticalWave": {"nominalVelocity": specimen.shear_velocity_m_s},
                        "density": specimen.density_kg_m3,
                    },
                    "surfaces": [{"id": 0, "name": "Top"}],
                },
            }
        ],
        "probes": [
            {
                "id": 0,
                "model": probe.model,
                "serie": "CONTACT",
                "conventionalRectangular": {
                    "centralFrequency": frequency_hz,
                    "length": length,
                    "width": width,
                    "elements": [{"id": 0, "acquisitionUnitId": 0, "connectorName": "UT"}],
                },
                "wedgeAssociation": {"wedgeId": 0, "mountingLocationId": 0},
            }
        ],
        "wedges": [
            {
                "id": 0,
                "model": "Contact",
                "serie": "Default",
                "angleBeamWedge": {
                    "width": 0.0,
                    "height": 0.0,
                    "length": 0.0,
                    "longitudinalVelocity": probe.couplant_velocity_m_s,
                    "mountingLocations": [{"id": 0, "wedgeAngle": 0.0, **zero}],
                },
                "positioning": {
                    "specimenId": 0,
                    "surfaceId": 0,
                    "uCoordinateOffset": 0.0,
                    "vCoordinateOffset": 0.0,
                    "skewAngle": 90.0,
                },
            }
        ],
    }
