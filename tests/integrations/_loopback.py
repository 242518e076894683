"""What the Ray tests check about ports: every listening socket of a Ray process (and of
the test's own, where it runs Ray in process) is on loopback. One copy for both tests."""

from __future__ import annotations

import os
import subprocess

#: Names in ``ss -ltnp``'s process column that belong to Ray.
RAY_PROCESSES = ("ray::", "raylet", "gcs_server", "ray_client", "dashboard", "ray")
LOOPBACK = ("127.0.0.1", "::ffff:127.0.0.1", "::1")


def ray_listeners(include_self: bool = False) -> list[str]:
    """``ss -ltnp`` lines of sockets that Ray's processes (and this one, if asked) listen on."""
    out = subprocess.run(["ss", "-ltnpH"], capture_output=True, text=True, check=True).stdout.splitlines()
    me = f"pid={os.getpid()},"
    return [line for line in out if any(k in line for k in RAY_PROCESSES) or (include_self and me in line)]


def beyond_loopback(lines: list[str]) -> list[str]:
    """The lines whose local address is not a loopback address."""
    return [line for line in lines if line.split()[3].rsplit(":", 1)[0].strip("[]") not in LOOPBACK]
