"""Key expressions of a teleoperation session: everything lives under ``mmt/<session>/``.

Examples
--------
>>> Keys("lab1").cmd
'mmt/lab1/cmd'
>>> Keys("lab1").status("slave")
'mmt/lab1/slave/status'
"""

from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = ["DEFAULT_SESSION", "ROOT", "Keys", "validate_session_name"]

ROOT = "mmt"
DEFAULT_SESSION = "default"
_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


def validate_session_name(name: str) -> str:
    """Return ``name`` if it is a single Zenoh key chunk without wildcards, else raise."""
    if not _NAME.match(name):
        raise ValueError(
            f"session name {name!r} must be 1-64 characters of letters, digits, '_', '-', '.'"
        )
    return name


@dataclass(frozen=True)
class Keys:
    """The key expressions of one session (see DESIGN.md's wire table)."""

    session: str = DEFAULT_SESSION

    def __post_init__(self) -> None:
        validate_session_name(self.session)

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.session}"

    @property
    def all(self) -> str:
        """Every key of this session (what the proxy forwards by default)."""
        return f"{self.prefix}/**"

    @property
    def cmd(self) -> str:
        """master → slave: handle position."""
        return f"{self.prefix}/cmd"

    @property
    def state(self) -> str:
        """slave → master: probe, contact point, contact force, echo of the last cmd."""
        return f"{self.prefix}/state"

    @property
    def estimate(self) -> str:
        """master → anyone: the current surface model."""
        return f"{self.prefix}/estimate"

    @property
    def env(self) -> str:
        """anyone → slave: the environment for the next stimulus."""
        return f"{self.prefix}/slave/env"

    @property
    def button(self) -> str:
        """master → lab console: the device button (:class:`~mmt.common.messages.Button`)."""
        return f"{self.prefix}/master/button"

    def alive(self, role: str) -> str:
        """The liveliness token a ``role`` process holds while it runs."""
        return f"{self.prefix}/alive/{role}"

    def status(self, role: str) -> str:
        """The status queryable of ``role`` (master, slave, netem)."""
        return f"{self.prefix}/{role}/status"
