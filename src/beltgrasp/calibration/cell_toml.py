"""Write calibration results into the cell's TOML, keeping everything else in it (comments included).

tomlkit edits the document in place: only the keys a calibration owns change, and a stamp comment says
when and by what.
"""

from __future__ import annotations

import datetime
from pathlib import Path
from typing import Any

import tomlkit

from beltgrasp.config import load_toml
from beltgrasp.errors import ConfigError


def write_values(path: Path, values: dict[str, Any], by: str) -> None:
    """Set ``values`` (dotted keys, e.g. ``"real.camera.T_flange_camera"`` to a table) in the TOML at
    ``path``, creating the file and the tables as needed.

    Raises:
        ConfigError: the file exists but is not TOML (it is left as it was).
    """
    text = path.read_text() if path.exists() else ""
    try:
        doc = tomlkit.parse(text)
    except tomlkit.exceptions.ParseError as exc:
        raise ConfigError(f"{path} is not valid TOML ({exc}); fix it before calibrating into it") from exc
    for dotted, value in values.items():
        *tables, key = dotted.split(".")
        node: Any = doc
        for name in tables:
            if name not in node:
                node[name] = tomlkit.table()
            node = node[name]
        if isinstance(value, dict):
            table = tomlkit.inline_table()
            table.update({k: [round(float(v), 7) for v in vs] for k, vs in value.items()})
            node[key] = table
        else:
            node[key] = value
        node[key].comment(f"{by}, {datetime.date.today().isoformat()}")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(tomlkit.dumps(doc))
    load_toml(path)  # what was written reads back as the settings' TOML
