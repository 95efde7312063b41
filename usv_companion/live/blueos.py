"""What BlueOS reads from the live page's server: its `/register_service` answer.

BlueOS's helper (bluerobotics/BlueOS, core/services/helper/main.py, `Helper.detect_service`)
scans the TCP ports listening on 0.0.0.0 or ::, reads the page's <title> from GET /, then
GET /register_service as JSON parsed into its `ServiceMetadata`: name, description, icon
(a Material Design icon name), company, version, webpage, api, and the optional route and
new_page (False: BlueOS shows the page inside its own, under a path prefix).
"""

from __future__ import annotations

from importlib import metadata
from typing import Any

#: The distribution whose version is reported.
DISTRIBUTION = "usv-companion"


def package_version() -> str:
    """The installed version of usv-companion ("0.0.0" when not installed)."""
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return "0.0.0"


def register_service() -> dict[str, Any]:
    """The `ServiceMetadata` BlueOS's helper expects from GET /register_service."""
    return {
        "name": "USV Companion",
        "description": "Live view of the closest-safe-approach controller: map, targets and "
        "their circles, distance, tracking error, filter, thrust; pause and continue",
        "icon": "mdi-sail-boat",
        "company": "usv-companion",
        "version": package_version(),
        "webpage": "",
        "api": "",
        "new_page": False,
    }
