"""Force Dimension devices (omega, delta, sigma, novint Falcon) behind :class:`HapticDevice`.

Optional extra ``forcedimension`` (``pip install mmt-telehaptics[forcedimension]``; needs the
Force Dimension SDK's libdhd). Unlike the Omni's driver, libdhd has no servo thread of its own:
the master's 1 kHz loop calls it directly, :meth:`read` at the start of a tick and
:meth:`command` at its end.

Assumptions about the wrapper ``forcedimension.dhd`` (its C names; the tests run against a
stand-in with this API): ``open() -> int`` (device ID, −1 on failure),
``errorGetLastStr() -> str``, ``getPosition(out, ID) -> int`` (fills ``out`` with x, y, z in
metres; negative on error), ``getLinearVelocity(out, ID) -> int`` (m/s), ``getButton(index,
ID) -> int``, ``setForce(f, ID) -> int`` (newtons), ``close(ID)``. libdhd's frame has x toward
the user and z up; this planar experiment maps device y → our x and device z → our y.
"""

from __future__ import annotations

from types import ModuleType
from typing import Any

from .devices import DeviceReading, limit_force

__all__ = ["ForceDimensionDevice"]


class ForceDimensionDevice:
    """A Force Dimension device as a planar :class:`HapticDevice`.

    Parameters
    ----------
    origin : (x, y, z), metres, device frame
        The device point that maps to our (0, 0); x is held there by ``plane_stiffness``.
    max_force : float
        Force limit in newtons (an omega.3 peaks at 12 N; the default keeps the paper's 3.3 N).
    dhd : optional
        The wrapper module (default ``forcedimension.dhd``); tests pass a stand-in.
    """

    def __init__(self, origin: tuple[float, float, float] = (0.0, 0.0, -0.03), *,
                 max_force: float = 3.3, plane_stiffness: float = 300.0,
                 dhd: ModuleType | Any = None) -> None:
        if dhd is None:
            try:
                from forcedimension import dhd
            except (ImportError, OSError) as err:  # OSError: libdhd is missing
                raise RuntimeError("Force Dimension devices need the forcedimension package: "
                                   "pip install 'mmt-telehaptics[forcedimension]'") from err
        self._dhd = dhd
        self.max_force = max_force
        self.origin = origin
        self.plane_stiffness = plane_stiffness
        self._id = dhd.open()
        if self._id < 0:
            raise RuntimeError(f"no Force Dimension device: {dhd.errorGetLastStr()}")
        self._p = [0.0, 0.0, 0.0]
        self._v = [0.0, 0.0, 0.0]
        self._f = [0.0, 0.0, 0.0]
        self.errors = 0

    def read(self, t: float) -> DeviceReading:
        d = self._dhd
        if d.getPosition(self._p, self._id) < 0 or d.getLinearVelocity(self._v, self._id) < 0:
            self.errors += 1  # keep the last good values; the loop must not stop on one
        x = self._p[1] - self.origin[1]
        y = self._p[2] - self.origin[2]
        return DeviceReading(x, y, self._v[1], self._v[2], bool(d.getButton(0, self._id)))

    def command(self, t: float, fx: float, fy: float) -> None:
        fx, fy = limit_force(fx, fy, self.max_force)
        # hold the handle in the plane of the experiment (device x = origin x)
        fplane = max(-1.0, min(1.0, self.plane_stiffness * (self.origin[0] - self._p[0])))
        self._f[0], self._f[1], self._f[2] = fplane, fx, fy
        if self._dhd.setForce(self._f, self._id) < 0:
            self.errors += 1

    def close(self) -> None:
        """Zero the force and release the device."""
        self._f[0] = self._f[1] = self._f[2] = 0.0
        self._dhd.setForce(self._f, self._id)
        self._dhd.close(self._id)
