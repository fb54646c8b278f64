"""Which addresses a server of ``sdfpack`` may bind: loopback, unless told otherwise."""

from __future__ import annotations

import ipaddress

from rich.console import Console

from realcell.errors import JobError


def is_loopback(host: str) -> bool:
    """Whether ``host`` (``localhost`` or an IP address) only reaches this machine."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_host(host: str, allow_remote: bool, console: Console,
               exposes: str = "request plans") -> None:
    """Raises unless ``host`` is a loopback address or ``allow_remote`` is set (then warns
    that anyone who reaches it can do what the server ``exposes``).

    Raises:
        JobError: ``--host: ADDRESS is not a loopback address; add --allow-remote ...``.
    """
    if is_loopback(host):
        return
    if not allow_remote:
        raise JobError("--host", None, f"{host} is not a loopback address; add --allow-remote "
                       f"to serve other machines")
    console.print(f"[yellow]warning:[/] serving on {host}: anyone who reaches it can "
                  f"{exposes}")
