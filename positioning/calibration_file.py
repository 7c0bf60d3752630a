"""The calibration file: JSON with, per sensor unit, K, R and c (Camera's conventions), Table 3.2's quantities,
their standard deviations and the reprojection RMS, and the object and procedure that produced them.
`calibration_to_dict` / `cameras_from_dict` are pure; `save_calibration` / `load_calibration` do the I/O."""

import json
from pathlib import Path

import numpy as np

from positioning.calibration import Calibration, parameter_sigmas
from positioning.camera import Camera

FORMAT = "quadstack.positioning.calibration"
VERSION = 1
CONVENTIONS = {
    "projection": "pixel ~ K R (X - c), (3.4); X in K_E (m)",
    "K_E": "z up, origin on the floor at the room's centre (the reference placement of the object fixes it)",
    "camera_frame": "+z along the viewing direction, +x along image columns (u), +y along image rows (v)",
    "R": "K_E -> camera frame",
    "units": {"K": "px", "c": "m", "table_3_2": "px except f_cm (cm)", "rotation_rad": "rad, camera frame"},
}


def default_path(data_dir="var") -> Path:
    """DATA_DIR/positioning/calibration.json."""
    return Path(data_dir) / "positioning" / "calibration.json"


def calibration_to_dict(calibration: Calibration, metadata: dict) -> dict:
    """The file's content; `metadata` (object name, date, procedure) is stored as given."""
    units = [{"id": k + 1, "K": unit.K.tolist(), "R": unit.R.tolist(), "c": unit.c.tolist(),
              "rms_reprojection_px": unit.rms_reprojection_px, "table_3_2": unit.table_3_2,
              "sigma": parameter_sigmas(cov)}
             for k, (unit, cov) in enumerate(zip(calibration.units, calibration.covariances))]
    return {"format": FORMAT, "version": VERSION, "conventions": CONVENTIONS, "metadata": metadata,
            "rms_reprojection_px": calibration.rms_reprojection_px,
            "object_points_m": calibration.object_points.tolist(),
            "placements": [{"R": p.R.tolist(), "t": p.t.tolist()} for p in calibration.placements],
            "sensor_units": units}


def cameras_from_dict(data: dict) -> list[Camera]:
    """The sensor units of a calibration file's content, in file order."""
    if data.get("format") != FORMAT or data.get("version") != VERSION:
        raise ValueError(f"not a {FORMAT} version {VERSION} file")
    return [Camera(np.array(u["K"], float), np.array(u["R"], float), np.array(u["c"], float))
            for u in data["sensor_units"]]


def save_calibration(path, calibration: Calibration, metadata: dict) -> Path:
    """Write the calibration file (creating its folder); returns its path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(calibration_to_dict(calibration, metadata), indent=1) + "\n")
    return path


def load_calibration(path) -> list[Camera]:
    """The sensor units of a calibration file."""
    return cameras_from_dict(json.loads(Path(path).read_text()))
