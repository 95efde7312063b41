"""Where the service's own parameters persist: a file beside the mission.

`MISSION.params` (e.g. `mission.yaml.params`; the mission file stays as written) holds the
values set from a ground station that differ from the mission's, one `NAME VALUE` line
each, as MAVProxy saves parameters (so `param load` reads it too). The service loads it at
start (`load`, then `assemble.session(mission, params=...)`) and writes it whenever the
session answers `ParamsChanged` (`save`, atomically: a power cut leaves the old file or the
new one). Deleting it puts every parameter back at the mission's value.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

from usv_companion.mavlink.params import number
from usv_companion.settings.param_file import read_param_file

#: The file's first line.
HEADER = (
    "# usv-companion: parameters of component 191 set from a ground station, applied over "
    "the mission (delete this file to use the mission's values)"
)


def path_for(mission: str | Path, directory: str | Path | None = None) -> Path:
    """The parameter file of a mission file: its name with `.params` appended, beside it or
    in `directory` (where the mission's own folder is read-only, e.g. /etc under systemd's
    ProtectSystem=strict: /var/lib/usv-companion)."""
    p = Path(mission)
    return (p.parent if directory is None else Path(directory)) / (p.name + ".params")


def load(path: str | Path) -> dict[str, float]:
    """The values in a parameter file ({} if there is none), read as any parameter file
    (`param_file`); a line that is not one raises SetupError("PATH: line N: ...")."""
    return read_param_file(path, missing_ok=True)


def save(path: str | Path, values: Mapping[str, float]) -> None:
    """Write the values (replacing the file atomically; none: the file is removed). Raises
    OSError when it cannot: the values stay in force in the session until it stops."""
    p = Path(path)
    if not values:
        p.unlink(missing_ok=True)
        return
    text = HEADER + "\n" + "".join(f"{k} {number(v)}\n" for k, v in values.items())
    tmp = p.with_name(p.name + ".tmp")
    with tmp.open("w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, p)
