"""Who can reach the bridge: address, TLS, allowed web origins, warnings. No rclpy, no SDK."""

from __future__ import annotations

import ipaddress
import ssl
from pathlib import Path

# The Foxglove app in a browser: its current address and the one it had as Foxglove
# Studio. A browser always sends the page's Origin and a page cannot change it; a
# native client (the desktop app's networking, a script) sends none.
APP_ORIGINS = ("https://app.foxglove.dev", "https://studio.foxglove.dev")


class AccessError(ValueError):
    """A listening set-up that cannot work; the message names the parameter."""


def is_loopback(address: str) -> bool:
    """Whether only this machine can reach address ('localhost', 127.0.0.0/8, ::1)."""
    if address == "localhost":
        return True
    try:
        return ipaddress.ip_address(address).is_loopback
    except ValueError:
        return False


def origin_refusal(origins: list[str], allowed: tuple[str, ...] | list[str]) -> str | None:
    """Return why a WebSocket handshake with these Origin header values is refused, or None.

    No Origin: a native client, which could connect whatever we checked. An Origin that is
    not the app's: a web page the user opened, which must never reach the rig (browsers
    apply no same-origin rule to WebSockets). Compared as RFC 6454 serializes an origin
    (scheme://host[:port], lower case, no trailing slash)."""
    if not origins:
        return None
    if len(origins) > 1:
        return f"{len(origins)} Origin headers ({', '.join(map(repr, origins))}): one at most"
    origin = origins[0].strip().lower().rstrip("/")
    if origin in {a.lower().rstrip("/") for a in allowed}:
        return None
    return (f"Origin {origins[0]!r} is not the Foxglove app's ({', '.join(allowed)}): "
            "a web page may not reach the rig")


def listening_refusal(address: str, tls: bool, insecure: bool) -> str | None:
    """Return why the bridge refuses address, or None: off this machine wss:// only, or insecure."""
    if is_loopback(address) or tls or insecure:
        return None
    return (f"address={address!r} is not localhost: serve it with TLS (tls_cert and tls_key; "
            "heli foxglove --tls-cert PEM --tls-key PEM) or say insecure:=true "
            "(heli foxglove --insecure) to serve it unencrypted")


def read_tls(cert: str, key: str) -> tuple[bytes | None, bytes | None]:
    """The PEM bytes of the tls_cert and tls_key files: both or neither."""
    if bool(cert) != bool(key):
        raise AccessError(f"tls_cert={cert!r} and tls_key={key!r}: give both (a PEM "
                          "certificate and its PKCS#8 key) or neither")
    if not cert:
        return None, None
    out = []
    for name, path in (("tls_cert", cert), ("tls_key", key)):
        try:
            out.append(Path(path).read_bytes())
        except OSError as err:
            raise AccessError(f"{name}={path!r}: cannot read it ({err.strerror})") from None
    return out[0], out[1]


def exposure_warning(address: str, read_only: bool, tls: bool) -> str | None:
    """What to tell a user whose bridge listens beyond this machine, or None."""
    if is_loopback(address):
        return None
    return (f"address={address!r} is not localhost: anyone who reaches this machine on "
            "that network can watch the rig"
            + (" (read_only:=true: they cannot change parameters)" if read_only else
               " and retune its controller and estimator (allowed by read_only:=false)")
            + ("" if tls else "; the connection is not encrypted (tls_cert, tls_key)"))


def tls_context(cert: str, key: str) -> ssl.SSLContext | None:
    """The server's TLS context from the tls_cert and tls_key files, or None (plain)."""
    pem, _ = read_tls(cert, key)
    if pem is None:
        return None
    context = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    try:
        context.load_cert_chain(cert, key)
    except ssl.SSLError as err:
        raise AccessError(f"tls_cert={cert!r}, tls_key={key!r}: not a PEM certificate and "
                          f"its private key ({err.reason or err})") from None
    return context
