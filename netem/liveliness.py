"""Liveliness tokens across the proxy: what one side holds, the other side sees.

A Zenoh liveliness token lives on the session that declared it, and a router forwards it, but
``mmt-netem`` is two separate sessions: without help a master behind the proxy never sees the
slave's token, and learns that the slave is gone only when its data go stale (200 ms, then the
50 ms fade). :class:`LivelinessMirror` subscribes to the tokens on ``keys`` on each session and
holds a token of the same key on the other one for as long as the original lives, so a killed
peer is seen across the proxy as fast as Zenoh withdraws its token, and a killed proxy takes
every mirrored token with it.

Tokens are not delayed, lost or reordered by the netem settings: a token is session state, not
a sample. The mirrored token's owner is the proxy, so each side sees the other's tokens as the
proxy's; its own tokens, seen back on the session that holds them, are ignored (no echo). Two
tokens of one key on the same side are mirrored as one, withdrawn when the first goes.
"""

from __future__ import annotations

import threading
from typing import Any

__all__ = ["LivelinessMirror"]


class LivelinessMirror:
    """Mirror the liveliness tokens on ``keys`` of session ``a`` onto ``b`` and back.

    Parameters
    ----------
    a, b : zenoh.Session
    keys : str
        Key expression of the tokens to mirror (the proxy's ``--keys``).
    """

    def __init__(self, a: Any, b: Any, keys: str) -> None:
        import zenoh

        self._put = zenoh.SampleKind.PUT
        self.sessions = (a, b)
        # Re-entrant: declaring a token may call our subscriber back on the same thread.
        self._lock = threading.RLock()
        # Per session, the tokens this mirror declared there: key -> token (None while it is
        # being declared, so the echo of our own declaration is already recognised).
        self._held: tuple[dict[str, Any], dict[str, Any]] = ({}, {})
        self._closed = False
        self.mirrored = 0  # tokens mirrored so far, both directions
        self.errors = 0  # tokens that could not be declared on the other side
        self._subscribers = [
            s.liveliness().declare_subscriber(keys, self._callback(i), history=True)
            for i, s in enumerate(self.sessions)
        ]

    def _callback(self, source: int):
        def on_sample(sample: Any) -> None:
            self._on(source, str(sample.key_expr), sample.kind == self._put)

        return on_sample

    def _on(self, source: int, key: str, alive: bool) -> None:
        target = 1 - source
        with self._lock:
            if self._closed or key in self._held[source]:
                return  # closing, or the echo of a token we hold on that session
            held = self._held[target]
            if alive and key not in held:
                held[key] = None
                try:
                    held[key] = self.sessions[target].liveliness().declare_token(key)
                except Exception:  # refused (an ACL) or the session is closing: count it
                    del held[key]
                    self.errors += 1
                    return
                self.mirrored += 1
            elif not alive and key in held:
                token = held.pop(key)
                if token is not None:
                    token.undeclare()

    def status(self) -> dict[str, Any]:
        """Counters, and the keys mirrored now onto the listen side (a) and the upstream
        side (b)."""
        with self._lock:
            return {"mirrored": self.mirrored, "errors": self.errors,
                    "toward_listen": sorted(self._held[0]),
                    "toward_upstream": sorted(self._held[1])}

    def close(self) -> None:
        """Stop mirroring and withdraw every mirrored token (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            tokens = [t for held in self._held for t in held.values() if t is not None]
            for held in self._held:
                held.clear()
        for sub in self._subscribers:
            try:
                sub.undeclare()
            except Exception:  # a session already closed
                pass
        for token in tokens:
            try:
                token.undeclare()
            except Exception:
                pass
