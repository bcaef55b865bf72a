"""Shared by every room: messages, keys, units, geometry, estimators, the CLI helper."""

# Prefer the pure sources over a stale compiled build (mmt.common.native).
from .native import guard as _guard

_guard()
