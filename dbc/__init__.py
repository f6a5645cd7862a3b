"""The CAN communication matrix (``hev_dct.dbc``), shipped as package data of ``tcu_service``."""

from importlib.resources import files
from pathlib import Path

DBC_FILENAME = "hev_dct.dbc"


def dbc_path() -> Path:
    """Filesystem path of the installed DBC file (works for editable and regular installs)."""
    return Path(str(files(__name__) / DBC_FILENAME))
