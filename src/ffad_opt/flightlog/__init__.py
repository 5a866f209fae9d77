"""Flight logs: read, validate and write the CSV flight-log format (see ``docs/flight-logs.md``).

A flight log is a CSV file with one header row and one row per sample.  ``time_s`` is required
and strictly increasing; every other column names a quantity and its unit by suffix
(``alpha_deg``, ``airspeed_kt``, ``nz_g`` ...).  :func:`read_log` converts every column to the
model's internal unit system (ft, ft/s, rad, rad/s, ft/s^2, lbf, s) and returns a
:class:`FlightLog` keyed by canonical channel names; :func:`write_log` writes the canonical file
columns back.

Modules: :mod:`.schema` (channels, units, the :class:`FlightLog` type), :mod:`.reader`
(:func:`read_log`), :mod:`.writer` (:func:`write_log`).
"""
from ffad_opt.flightlog.reader import read_log
from ffad_opt.flightlog.schema import (ACCEPTED_UNITS, CANONICAL_COLUMNS, CHANNEL_UNITS, G0_FPS2, GAP_FACTOR,
                                       INPUT_CHANNELS, JITTER_TOLERANCE, OUTPUT_CHANNELS,
                                       STRUCTURAL_CHANNELS, SURFACE_COLUMNS_KEY, FlightLog, format_number,
                                       parse_column, surface_columns)
from ffad_opt.flightlog.writer import write_log

__all__ = [
    "FlightLog",
    "read_log",
    "write_log",
    "parse_column",
    "format_number",
    "CHANNEL_UNITS",
    "INPUT_CHANNELS",
    "OUTPUT_CHANNELS",
    "STRUCTURAL_CHANNELS",
    "CANONICAL_COLUMNS",
    "ACCEPTED_UNITS",
    "G0_FPS2",
    "GAP_FACTOR",
    "JITTER_TOLERANCE",
    "SURFACE_COLUMNS_KEY",
    "surface_columns",
]
