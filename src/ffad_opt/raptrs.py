"""Read UMN UAV-lab RAPTRS HDF5 flight logs into a :class:`~ffad_opt.flightlog.FlightLog`.

RAPTRS logs every signal of the 50 Hz flight-management-unit frame as a 1-D HDF5 dataset
whose name carries its SI unit (``vIAS_ms``, ``Pitch_rad``, ``AccelZ_mss`` ...), in the groups
``/Sensors`` (raw sensors), ``/Sensor-Processing`` (air data, EKF) and ``/Control``
(control-law outputs and effector commands).  :func:`read_raptrs` picks the datasets listed in
:data:`SOURCES`, converts SI to internal units and forms each symmetric surface pair
``delta_i = (cmdTEiL_rad + cmdTEiR_rad) / 2``.  The structural accelerometers, when logged, are
the extra IMUs ``/Sensors/Imu/<Location>/AccelZ_mss`` of the UMN flexible-wing vehicles
(locations ``CenterFwd``, ``CenterAft``, ``LeftFwd``, ``RightFwd``, ``LeftAft``, ``RightAft``, the
names of the UMN UAV Lab's RAPTRS loaders); the wing stations are the mean of the left and
right sensors (the symmetric part, like the surfaces).  ``docs/flight-logs.md`` documents the
mapping.

:func:`write_raptrs` is the inverse, for sample and test files: it writes a ``FlightLog`` in
this layout (the default dataset of every signal, both sides of a pair equal, true airspeed
turned back into indicated airspeed with the log's altitude), so that :func:`read_raptrs` gives
the log back.  ``scripts/make_raptrs_sample.py`` uses it for ``data/flighttest/*_raptrs.h5``.

h5py is imported inside the functions, so importing this module is cheap.
"""
from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from ffad_opt.errors import FlightLogError
from ffad_opt.flightlog import FlightLog, format_number

__all__ = ["SOURCES", "Source", "ACCEL_SIDES", "read_raptrs", "is_hdf5", "raptrs_datasets", "write_raptrs"]

_FT_PER_M = 1.0 / 0.3048


@dataclass(frozen=True)
class Source:
    """Where one signal comes from: explicit ``paths`` tried in order, then a search.

    The search looks, group by group, for datasets whose base name is in ``names`` anywhere
    below the group; the first group with exactly one match wins (several matches in a group
    are ambiguous and refused).  ``factor`` converts the SI value to internal units.
    """

    key: str
    paths: tuple[str, ...]
    names: tuple[str, ...]
    groups: tuple[str, ...]
    factor: float
    unit: str  # unit suffix in the HDF5 file, recorded in FlightLog.units_in_file
    required: bool = True


def _accel(key: str, location: str) -> Source:
    """An optional structural accelerometer: z specific force of the IMU at ``location``."""
    return Source(key, (f"/Sensors/Imu/{location}/AccelZ_mss",), (), (), _FT_PER_M, "mps2", required=False)


#: structural channel -> the dataset keys whose mean it is (one key: that sensor alone)
ACCEL_SIDES = {
    "accel_cb_fwd": ("accel_cb_fwd",),
    "accel_cb_aft": ("accel_cb_aft",),
    "accel_wing_fwd": ("accel_wing_fwd_L", "accel_wing_fwd_R"),
    "accel_wing_aft": ("accel_wing_aft_L", "accel_wing_aft_R"),
}


def _surface(i: int, side: str) -> Source:
    name = f"cmdTE{i}{side}_rad"
    return Source(f"delta{i}_{side}", (f"/Control/{name}",), (name,), ("/Control",), 1.0, "rad")


SOURCES: tuple[Source, ...] = (
    Source("time", ("/Sensors/Fmu/Time_us", "/Sensors/Fmu/Time_s"), ("Time_us", "Time_s"),
           ("/Sensors", "/Sensor-Processing"), 1.0, "s"),
    *(_surface(i, side) for i in range(1, 5) for side in ("L", "R")),
    Source("throttle", ("/Control/cmdMotor_nd",), ("cmdMotor_nd",), ("/Control",), 1.0, "nd",
           required=False),
    Source("airspeed", ("/Sensor-Processing/vIAS_ms",), ("vIAS_ms",), ("/Sensor-Processing",),
           _FT_PER_M, "mps"),
    Source("alpha", ("/Sensor-Processing/alpha_rad",), ("alpha_rad", "Alpha_rad"),
           ("/Sensor-Processing",), 1.0, "rad"),
    Source("theta", ("/Sensor-Processing/Pitch_rad",), ("Pitch_rad",), ("/Sensor-Processing",),
           1.0, "rad"),
    Source("q", ("/Sensor-Processing/GyroY_rads", "/Sensors/Fmu/Mpu9250/GyroY_rads"),
           ("GyroY_rads",), ("/Sensor-Processing", "/Sensors"), 1.0, "radps"),
    Source("az", ("/Sensor-Processing/AccelZ_mss", "/Sensors/Fmu/Mpu9250/AccelZ_mss"),
           ("AccelZ_mss",), ("/Sensor-Processing", "/Sensors"), _FT_PER_M, "mps2"),
    Source("altitude", ("/Sensor-Processing/Alt_m", "/Sensor-Processing/hBaro_m"),
           ("Alt_m", "hBaro_m"), ("/Sensor-Processing",), _FT_PER_M, "m", required=False),
    _accel("accel_cb_fwd", "CenterFwd"),
    _accel("accel_cb_aft", "CenterAft"),
    _accel("accel_wing_fwd_L", "LeftFwd"),
    _accel("accel_wing_fwd_R", "RightFwd"),
    _accel("accel_wing_aft_L", "LeftAft"),
    _accel("accel_wing_aft_R", "RightAft"),
)
"""The signals read, in order.  Keys are the names accepted by ``datasets=`` overrides."""

_BY_KEY = {s.key: s for s in SOURCES}


def is_hdf5(path: str | os.PathLike) -> bool:
    """True when ``path`` is an existing HDF5 file (checks the signature only)."""
    import h5py

    try:
        return bool(h5py.is_hdf5(os.fspath(path)))
    except OSError:
        return False


def read_raptrs(
    path: str | os.PathLike,
    *,
    start_s: float | None = None,
    end_s: float | None = None,
    datasets: Mapping[str, str] | None = None,
    ias_altitude_ft: float | None = None,
) -> FlightLog:
    """Read a RAPTRS HDF5 log (opened read-only) and return it in internal units.

    ``start_s``/``end_s`` keep only samples with ``start_s <= time_s <= end_s`` (log time,
    i.e. ``Time_us / 1e6``), applied before validation so a gap outside the window does not
    matter.  ``datasets`` overrides the dataset used for a signal, ``{"q":
    "/Sensors/Fmu/Mpu9250/GyroY_rads"}``; keys are those of :data:`SOURCES` (``time``,
    ``delta1_L`` ... ``delta4_R``, ``throttle``, ``airspeed``, ``alpha``, ``theta``, ``q``,
    ``az``, ``altitude``, ``accel_cb_fwd``, ``accel_cb_aft``, ``accel_wing_fwd_L``/``_R``,
    ``accel_wing_aft_L``/``_R``).  An override must hold the same SI unit as the default, except
    ``time``, whose unit comes from its name (``..._us`` or ``..._s``).

    The airspeed dataset (``vIAS_ms``) is *indicated* airspeed; the model's airspeed is true
    airspeed, so it is converted with ``TAS = IAS / sqrt(sigma(h))`` (IAS taken as EAS: low
    Mach, no position error) using the logged altitude, or ``ias_altitude_ft`` when the log
    has none (a log with neither is refused).

    The returned log's ``metadata`` records the source file, its SHA-256 and the dataset
    used for every channel.  Every problem raises :class:`FlightLogError` naming the dataset.
    """
    import h5py

    p = Path(path)
    if not p.exists():
        raise FlightLogError(f"{p}: RAPTRS log does not exist")
    if p.is_dir():
        raise FlightLogError(f"{p}: is a directory, not a RAPTRS HDF5 log")
    overrides = dict(datasets or {})
    for key in overrides:
        if key not in _BY_KEY:
            raise FlightLogError(
                f"unknown dataset override {key!r}; accepted: {', '.join(_BY_KEY)}"
            )
    if not is_hdf5(p):
        raise FlightLogError(f"{p}: not an HDF5 file (RAPTRS logs are HDF5)")
    try:
        fh = h5py.File(p, "r")
    except OSError as exc:
        raise FlightLogError(f"{p}: cannot open HDF5 file ({exc})") from None
    with fh:
        try:
            raw, used = _read_all(fh, overrides)
        except FlightLogError as exc:
            raise FlightLogError(f"{p}: {exc}") from None
    return _build(p, raw, used, start_s, end_s, ias_altitude_ft)


def _read_all(fh, overrides: Mapping[str, str]):
    raw: dict[str, np.ndarray] = {}
    used: dict[str, str] = {}
    n = None
    time_path = None
    for src in SOURCES:
        path = overrides.get(src.key) or _locate(fh, src)
        if path is None:
            continue  # optional and absent
        values = _dataset(fh, path)
        if src.key in overrides and src.key != "time":
            _check_override_unit(src, path)
        if src.key == "time":
            base = path.rsplit("/", 1)[-1]
            if base.endswith("_us"):
                values = values / 1e6
            elif base.endswith("_ms"):
                values = values / 1e3
            elif not base.endswith("_s"):
                raise FlightLogError(
                    f"time dataset {path} has no unit suffix _us, _ms or _s in its name"
                )
            n = values.size
            time_path = path
        elif values.size != n:
            raise FlightLogError(
                f"dataset {path} has {values.size} samples but the time dataset {time_path} "
                f"has {n}"
            )
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise FlightLogError(
                f"dataset {path} has a non-finite value ({format_number(values[bad[0]])}) at sample "
                f"{bad[0] + 1}"
            )
        if src.key == "airspeed" and values.min() < 0:
            k = int(np.argmin(values))
            raise FlightLogError(f"dataset {path} has a negative airspeed ({format_number(values[k])} m/s) at sample {k + 1}")
        raw[src.key] = values * src.factor if src.factor != 1.0 else values
        used[src.key] = path
    return raw, used


def _check_override_unit(src: Source, path: str) -> None:
    """A --dataset override must carry the signal's SI unit suffix (q needs ``_rads``, not ``_rad``)."""
    want = sorted({n.rsplit("/", 1)[-1].rsplit("_", 1)[-1] for n in src.names + src.paths})
    base = path.rsplit("/", 1)[-1]
    got = base.rsplit("_", 1)[-1] if "_" in base else ""
    if got not in want:
        raise FlightLogError(
            f"--dataset {src.key}={path}: the name's unit suffix is {('_' + got) if got else 'missing'}, but "
            f"{src.key} needs a dataset in {' or '.join('_' + w for w in want)} (RAPTRS names carry their SI unit)")


def _locate(fh, src: Source) -> str | None:
    import h5py

    for path in src.paths:
        if isinstance(fh.get(path), h5py.Dataset):
            return path
    searched = []
    for group_path in src.groups:
        group = fh.get(group_path)
        if not isinstance(group, h5py.Group):
            continue
        searched.append(group_path)
        found: list[str] = []

        def visit(name, obj, _found=found, _group=group_path):
            if isinstance(obj, h5py.Dataset) and name.rsplit("/", 1)[-1] in src.names:
                _found.append(f"{_group}/{name}")

        group.visititems(visit)
        if len(found) == 1:
            return found[0]
        if len(found) > 1:
            raise FlightLogError(
                f"ambiguous {src.key}: {src.paths[0]} is absent and {len(found)} candidates "
                f"exist ({', '.join(sorted(found))}); choose one with --dataset "
                f"{src.key}=PATH"
            )
    if not src.required:
        return None
    also = f" (nor any dataset named {' or '.join(src.names)} under {', '.join(src.groups)})"
    raise FlightLogError(
        f"missing required dataset {' or '.join(src.paths)}{also}"
    )


def _dataset(fh, path: str) -> np.ndarray:
    import h5py

    obj = fh.get(path)
    if obj is None:
        raise FlightLogError(f"missing dataset {path}")
    if not isinstance(obj, h5py.Dataset):
        raise FlightLogError(f"{path} is a group, not a dataset")
    if obj.dtype.kind not in "biuf":
        raise FlightLogError(f"dataset {path} is not numeric (dtype {obj.dtype})")
    values = np.asarray(obj[()], dtype=np.float64)
    if values.ndim > 1:
        if sum(d > 1 for d in values.shape) > 1:
            raise FlightLogError(f"dataset {path} has shape {values.shape}; expected 1-D")
        values = values.reshape(-1)
    elif values.ndim == 0:
        raise FlightLogError(f"dataset {path} is a scalar; expected a 1-D time series")
    return values


def _build(p: Path, raw, used, start_s, end_s, ias_altitude_ft=None) -> FlightLog:
    time_s = raw["time"]
    mask = np.ones(time_s.size, dtype=bool)
    if start_s is not None:
        mask &= time_s >= start_s
    if end_s is not None:
        mask &= time_s <= end_s
    kept = int(np.count_nonzero(mask))
    if kept < 2:
        span = f"{format_number(time_s[0])}..{format_number(time_s[-1])} s" if time_s.size else "no samples"
        raise FlightLogError(
            f"{p}: {kept} samples in the window [{start_s}, {end_s}] s; the log spans {span}"
        )
    channels: dict[str, np.ndarray] = {}
    units: dict[str, str] = {}
    metadata = {
        "source": p.name,
        "source_format": "RAPTRS HDF5",
        "source_sha256": _sha256(p),
        "dataset.time_s": used["time"],
    }
    for i in range(1, 5):
        left, right = raw[f"delta{i}_L"], raw[f"delta{i}_R"]
        channels[f"delta{i}"] = 0.5 * (left + right)
        units[f"delta{i}"] = "rad"
        metadata[f"dataset.delta{i}"] = f"mean({used[f'delta{i}_L']}, {used[f'delta{i}_R']})"
    for key in ("throttle", "airspeed", "alpha", "theta", "q", "az", "altitude"):
        if key in raw:
            channels[key] = raw[key]
            units[key] = _BY_KEY[key].unit
            metadata[f"dataset.{key}"] = used[key]
    for channel, keys in ACCEL_SIDES.items():  # structural accelerometers (optional)
        present = [k for k in keys if k in raw]
        if present:
            channels[channel] = sum(raw[k] for k in present) / len(present)
            units[channel] = "mps2"
            metadata[f"dataset.{channel}"] = (used[present[0]] if len(present) == 1 else
                                              f"mean({', '.join(used[k] for k in present)})")
    if "airspeed" in channels and "IAS" in used["airspeed"].rsplit("/", 1)[-1]:
        from ffad_opt import atmosphere

        if "altitude" in channels:
            h = channels["altitude"]
            how = f"IAS/sqrt(sigma(h)) with h from {used['altitude']}"
        elif ias_altitude_ft is not None:
            h = np.full_like(channels["airspeed"], float(ias_altitude_ft))
            how = f"IAS/sqrt(sigma(h)) at the given altitude {float(ias_altitude_ft):g} ft"
        else:
            raise FlightLogError(
                f"{p}: {used['airspeed']} is indicated airspeed and the log has no altitude dataset "
                "(Alt_m, hBaro_m) to convert it to true airspeed; give the altitude (convert --altitude-ft)")
        try:
            sigma = atmosphere.density_ratio(np.asarray(h, float))
        except Exception as exc:  # out-of-range altitude samples
            raise FlightLogError(f"{p}: cannot convert indicated to true airspeed: {exc}") from None
        channels["airspeed"] = channels["airspeed"] / np.sqrt(sigma)
        metadata["airspeed_conversion"] = f"true airspeed from indicated: {how} (IAS taken as EAS)"
    if start_s is not None or end_s is not None:
        metadata["window_s"] = f"{'' if start_s is None else start_s}..{'' if end_s is None else end_s}"
    try:
        return FlightLog(
            time_s[mask], {k: v[mask] for k, v in channels.items()}, units, p, metadata
        )
    except FlightLogError as exc:
        raise FlightLogError(f"{p}: {exc}") from None


def _sha256(p: Path) -> str:
    digest = hashlib.sha256()
    with open(p, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def raptrs_datasets(log: FlightLog) -> dict[str, np.ndarray]:
    """The RAPTRS datasets (SI units, each signal's default path) that :func:`read_raptrs` reads
    back as ``log``: ``Time_us`` (integer microseconds), both sides of every surface pair and
    of the wing accelerometers equal to the symmetric value, indicated airspeed
    ``IAS = TAS sqrt(sigma(h))`` with the log's altitude.  A channel RAPTRS does not log
    (``thrust``: it logs the motor command) is left out; a log without the channels the reader
    requires (``delta1..4``, ``airspeed``, ``alpha``, ``theta``, ``q``, ``az``, ``altitude`` for
    the airspeed) is refused with :class:`FlightLogError`."""
    from ffad_opt import atmosphere

    ch = log.channels
    missing = [c for c in ("delta1", "delta2", "delta3", "delta4", "airspeed", "alpha", "theta", "q", "az",
                           "altitude") if c not in ch]
    if missing:
        raise FlightLogError(f"{log.source or 'flight log'}: cannot write a RAPTRS log without "
                             f"{', '.join(missing)} (RAPTRS logs every one of them)")
    out: dict[str, np.ndarray] = {_BY_KEY["time"].paths[0]: np.rint(log.time_s * 1e6).astype(np.uint64)}
    for key in ("delta1_L", "delta1_R", "delta2_L", "delta2_R", "delta3_L", "delta3_R", "delta4_L", "delta4_R"):
        out[_BY_KEY[key].paths[0]] = np.array(ch[key.split("_")[0]], dtype=np.float64)
    if "throttle" in ch:
        out[_BY_KEY["throttle"].paths[0]] = np.array(ch["throttle"], dtype=np.float64)
    sigma = np.asarray(atmosphere.density_ratio(np.asarray(ch["altitude"], float)), float)
    si = {"airspeed": ch["airspeed"] * np.sqrt(sigma), "alpha": ch["alpha"], "theta": ch["theta"], "q": ch["q"],
          "az": ch["az"], "altitude": ch["altitude"]}
    for channel, keys in ACCEL_SIDES.items():
        if channel in ch:
            si.update({k: ch[channel] for k in keys})
    for key, values in si.items():
        out[_BY_KEY[key].paths[0]] = np.asarray(values, dtype=np.float64) / _BY_KEY[key].factor
    return out


def write_raptrs(path: str | os.PathLike, log: FlightLog, attributes: Mapping[str, str] | None = None) -> Path:
    """Write ``log`` as a RAPTRS-layout HDF5 file at ``path`` (:func:`raptrs_datasets`), with
    ``attributes`` (e.g. provenance) as attributes of the root group.  A plain writer: commands
    and scripts call it through :class:`ffad_opt.output_files.OutputFiles` (atomic, never an
    input, ``--force``)."""
    import h5py

    datasets = raptrs_datasets(log)
    p = Path(path)
    with h5py.File(p, "w", track_order=True) as fh:
        for key, value in (attributes or {}).items():
            fh.attrs[key] = str(value)
        for name, values in datasets.items():
            fh.create_dataset(name, data=values)
    return p
