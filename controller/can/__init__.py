"""The CAN contract (``jumbo.dbc``) and the controller's CAN adapter.

``jumbo.dbc`` is data: the simulator reads the same file. Importing this package imports no
third-party library; :mod:`.codec` uses cantools and :mod:`.bus` python-can.
"""

from importlib.resources import files
from pathlib import Path


def dbc_path() -> Path:
    return Path(str(files(__package__) / "jumbo.dbc"))
