"""A local Ray instance that only this host can reach, and that leaves nothing behind.

Binding. Ray (2.x) has no bind-address option: every server it starts (GCS, raylets, object
manager, core workers, the driver's own gRPC server, the agents) listens on all interfaces unless
the node's IP is a loopback address, and ``ray.init(_node_ip_address="127.0.0.1")`` alone does not
make it one (``ray.init`` swaps localhost for the routable address). Ray's single-machine mode
(``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``, read when ``ray`` is imported; the module constant if it
already was) makes the node IP 127.0.0.1, and then every server binds to loopback. We set it, then
check the node IP after ``ray.init`` and refuse to go on if it is not loopback. Ray's token
authentication (its default since 2.5x) stays on as a second guard; we give each instance its own
token so that nothing is read from or written to ``~/.ray``.

Cleanup. Ray ties its GCS and raylets to the driver (Linux parent-death signal) and its workers to
the raylet, but its dashboard and runtime-env agents outlive a SIGKILLed driver by about a minute,
and it never removes its session folder. So each instance gets its own ``_temp_dir``
(``asrl-ray-*`` in the temporary directory) and a watchdog process that holds the read end of a
pipe whose write end only the driver has: when the driver ends, however it ends, the pipe reads
EOF and the watchdog kills (TERM, then KILL) every process that carries this instance's marker in
its environment or holds a file in its ``_temp_dir``, then deletes the folder.
"""

from __future__ import annotations

import ipaddress
import os
import subprocess
import sys
import tempfile
import uuid
from dataclasses import dataclass
from typing import Any

MARKER_VAR = "ASRL_RAY_OWNER"
SCRATCH_VAR = "ASRL_SCRATCH"
"""Where the instance's tasks make their scratch folders: inside its ``_temp_dir``, so they go
with it."""

_WATCHDOG = r"""
import os, shutil, signal, sys, time
marker, temp_dir, driver = sys.argv[1], sys.argv[2], int(sys.argv[3])
sys.stdin.buffer.read()  # returns at EOF: the driver has closed the pipe or died
tag = (sys.argv[4] + "=" + marker).encode()

def owned():
    found = []
    for d in os.listdir("/proc"):
        if not d.isdigit() or int(d) in (os.getpid(), driver):
            continue
        try:
            with open(f"/proc/{d}/environ", "rb") as f:
                hit = tag in f.read().split(b"\0")
            if not hit:  # setproctitle may clobber environ: look at the open files too
                for fd in os.listdir(f"/proc/{d}/fd"):
                    try:
                        if os.readlink(f"/proc/{d}/fd/{fd}").startswith(temp_dir + "/"):
                            hit = True
                            break
                    except OSError:
                        pass
        except OSError:
            continue
        if hit:
            found.append(int(d))
    return found

for sig, pause in ((signal.SIGTERM, 1.0), (signal.SIGKILL, 0.3)):
    for pid in owned():
        try:
            os.kill(pid, sig)
        except OSError:
            pass
    time.sleep(pause)
shutil.rmtree(temp_dir, ignore_errors=True)
"""


@dataclass
class LocalRay:
    """A started instance: ``stop()`` shuts Ray down and waits for the watchdog's cleanup."""

    temp_dir: str
    watchdog: subprocess.Popen[bytes]
    pipe_w: int
    saved_env: dict[str, str | None]
    saved_cluster_flag: bool

    def stop(self, timeout: float = 10.0) -> None:
        import ray

        try:
            ray.shutdown()
        finally:
            from ray._private import ray_constants

            ray_constants.ENABLE_RAY_CLUSTER = self.saved_cluster_flag  # the process's own again
            for k, v in self.saved_env.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
            if self.pipe_w >= 0:
                os.close(self.pipe_w)
                self.pipe_w = -1
            try:
                self.watchdog.wait(timeout)
            except subprocess.TimeoutExpired:
                self.watchdog.kill()


def start_local_ray(num_cpus: int, dashboard: bool, init: dict[str, Any]) -> LocalRay:
    """``ray.init`` of a new loopback-only instance with its watchdog (Linux)."""
    names = (
        MARKER_VAR,
        SCRATCH_VAR,
        "RAY_AUTH_MODE",
        "RAY_AUTH_TOKEN",
        "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER",
    )
    saved_env = {k: os.environ.get(k) for k in names}
    os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"  # read when ray is imported ...
    import ray
    from ray._private import ray_constants

    saved_flag = bool(ray_constants.ENABLE_RAY_CLUSTER)
    ray_constants.ENABLE_RAY_CLUSTER = False  # ... or set here, if it was imported before

    marker = uuid.uuid4().hex
    temp_dir = os.path.realpath(tempfile.mkdtemp(prefix="asrl-ray-"))
    r, w = os.pipe()  # O_CLOEXEC: no child of the driver inherits the write end
    watchdog = subprocess.Popen(
        [sys.executable, "-c", _WATCHDOG, marker, temp_dir, str(os.getpid()), MARKER_VAR],
        stdin=r, start_new_session=True, env={k: v for k, v in os.environ.items()
                                              if k != MARKER_VAR},
    )  # fmt: skip
    os.close(r)
    handle = LocalRay(temp_dir, watchdog, w, saved_env, saved_flag)
    os.environ.update({MARKER_VAR: marker, SCRATCH_VAR: temp_dir, "RAY_AUTH_MODE": "token",
                       "RAY_AUTH_TOKEN": uuid.uuid4().hex + uuid.uuid4().hex})  # fmt: skip
    try:
        kwargs: dict[str, Any] = dict(init, num_cpus=num_cpus, include_dashboard=dashboard,
                                      _temp_dir=temp_dir)  # fmt: skip
        if dashboard:
            kwargs["dashboard_host"] = "127.0.0.1"
        ray.init(**kwargs)
        ip = ray.util.get_node_ip_address()
        if not ipaddress.ip_address(ip).is_loopback:
            raise RuntimeError(
                f"the local Ray instance took the address {ip}, not a loopback one, so it "
                "would be reachable from other hosts; stopped it (this Ray version ignores "
                "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0; start Ray yourself and pass --ray-address)"
            )
    except BaseException:
        handle.stop()
        raise
    return handle
