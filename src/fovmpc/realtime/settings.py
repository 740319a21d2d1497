"""Settings of the LCM nodes, read from TOML.

- The controller node (``--config FILE``) reads the file's ``[controller]`` table as a
  :class:`~fovmpc.controller.ControllerConfig` (absent: defaults), so a scenario file serves as its
  configuration too.
- The simulator node (``--scenario FILE``) reads a scenario file (:func:`fovmpc.runs.scenario.load_scenario`,
  the same file ``fovmpc run`` reads, with its optional ``[realtime]`` table) and builds its world with
  :func:`fovmpc.world.build.build_world`.

Unknown keys raise ``ValueError`` naming the file and the key.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from ..controller import ControllerConfig

__all__ = ["controller_config_from_text", "read_text"]


def read_text(path: str | Path) -> str:
    """The text of a settings file (``FileNotFoundError`` names the path)."""
    from ..io import check_input_file

    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"no such settings file: {p}")
    check_input_file(p, "settings file", max_bytes=1 << 20)  # a FIFO or a directory is refused, not read
    return p.read_text(encoding="utf-8")


def _parse(text: str, where: str) -> dict[str, Any]:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{where}: invalid TOML: {exc}") from None
    return data


def controller_config_from_text(text: str, where: str = "config") -> ControllerConfig:
    """:class:`~fovmpc.controller.ControllerConfig` from the ``[controller]`` table of TOML ``text``
    (``""`` or no such table: the defaults)."""
    data = _parse(text, where)
    table = data.get("controller", {})
    try:
        return ControllerConfig.from_mapping(table, "controller")
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from None
