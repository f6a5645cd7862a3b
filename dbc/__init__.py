"""The CAN communication matrix (``hev_dct.dbc``), shipped as package data ``hevcan.dbc`` (the file lives in the top-level ``dbc/`` folder)."""

from importlib.resources import files
from pathlib import Path

DBC_FILENAME = "hev_dct.dbc"


def dbc_path() -> Path:
    """Filesystem path of the installed DBC file (works for editable and regular installs)."""
    return Path(str(files(__name__) / DBC_FILENAME))
