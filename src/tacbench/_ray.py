"""Connecting to Ray, shared by collection and evaluation (``backend="ray"``).

``connect(address, num_cpus, purpose)`` returns whether this call started a private Ray (the
caller then shuts it down). ``address="local"`` starts a private Ray bound to 127.0.0.1 only;
any other address (``"auto"``: the running cluster) connects to an existing cluster.
"""

from __future__ import annotations

import os
import sys

from tacbench._deps import require

LOOPBACK_VAR = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


def connect(address: str, num_cpus: int, purpose: str):
    """Initialise Ray for ``purpose`` unless it already is; returns ``(ray, owns)``."""
    if address == "local" and "ray" not in sys.modules:
        # Ray reads this once, at import: with it, a local Ray binds every port to 127.0.0.1
        # (by default it listens on all interfaces). Its child processes inherit it.
        os.environ.setdefault(LOOPBACK_VAR, "0")
    ray = require("ray", purpose)
    if ray.is_initialized():
        return ray, False
    if address == "local":
        if os.environ.get(LOOPBACK_VAR) != "0":
            raise RuntimeError(
                f"a private Ray must bind to 127.0.0.1 only: set {LOOPBACK_VAR}=0 before "
                "Ray is imported (or start a cluster yourself and pass its address)")
        ray.init(num_cpus=num_cpus, include_dashboard=False, configure_logging=False, log_to_driver=False)
        return ray, True
    try:
        ray.init(address=address, log_to_driver=False)
    except ConnectionError as err:
        raise RuntimeError(
            f"no Ray cluster at {address!r} ({err}); start one (`ray start --head "
            "--node-ip-address 127.0.0.1` with RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0) or use "
            "ray_address='local'") from None
    return ray, False
