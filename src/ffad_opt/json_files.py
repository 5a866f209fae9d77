"""Reading a JSON input file of a command (an ``identify --json`` file, an excitation file):
the text decoded, or one :class:`~ffad_opt.errors.InputError` line naming the option and why
(unreadable, not JSON, nested too deeply for the decoder, not a JSON object)."""
from __future__ import annotations

import json
from pathlib import Path

from ffad_opt.errors import InputError

__all__ = ["read_json_object"]


def read_json_object(path, where: str, what: str = "a JSON object") -> dict:
    """The JSON object in ``path``; ``where`` starts every message (e.g. ``--identified ID.json``),
    ``what`` names the object expected when the file holds another JSON value."""
    try:
        doc = json.loads(Path(path).read_text())
    except OSError as exc:
        raise InputError(f"{where}: cannot read ({exc.strerror or exc})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{where}: not a JSON file ({exc})") from None
    except RecursionError:   # nested too deeply for the decoder
        raise InputError(f"{where}: not a JSON file (nested too deeply)") from None
    if not isinstance(doc, dict):
        raise InputError(f"{where}: expected {what}")
    return doc
