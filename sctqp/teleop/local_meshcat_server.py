"""A meshcat server whose web page listens on 127.0.0.1 (or a host asked for) and that never outlives its
parent (``python -m`` this module).

meshcat 0.3.2's own server binds its ZeroMQ socket to 127.0.0.1 but its web server to every interface; this
one binds the ZeroMQ socket to 127.0.0.1 and the web server to ``--host`` (default 127.0.0.1). It prints
``zmq_url=...`` and ``web_url=...`` like meshcat's, then serves until its stdin reaches end of file or its
parent process is gone: :func:`start` gives it a pipe as stdin whose only writer is the parent, so however
the parent ends (SIGKILL included) the server exits within :data:`PARENT_POLL` s and frees its ports.
"""

from __future__ import annotations

import argparse
import ipaddress
import os
import subprocess
import sys
import threading
from typing import Any

__all__ = ["LOCALHOST", "PARENT_POLL", "host_problem", "is_loopback", "start", "url_host"]

LOCALHOST = "127.0.0.1"
#: s between the server's checks that its parent still exists (besides waiting for its stdin's end).
PARENT_POLL = 0.5


def is_loopback(host: str) -> bool:
    """True for an address only this machine reaches (127.0.0.0/8, ::1, "localhost")."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def host_problem(host: str) -> str | None:
    """What is wrong with ``host`` as the live view's address, in one line (None: nothing)."""
    if host == "localhost":
        return None
    try:
        ipaddress.ip_address(host)
    except ValueError:
        return (
            f"--host must be an IP address of this machine (127.0.0.1, the default; ::1; 0.0.0.0 for every "
            f"interface), got {host!r}"
        )
    return None


def url_host(host: str) -> str:
    """``host`` as it is written in a URL (an IPv6 address in brackets)."""
    return f"[{host}]" if ":" in host else host


def _local_bridge(host: str, **kwargs: Any) -> Any:
    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    class LocalBridge(ZMQWebSocketBridge):  # type: ignore[misc]
        def make_app(self) -> Any:
            app = super().make_app()
            listen = app.listen

            def listen_on_host(port: int, **options: Any) -> Any:
                return listen(port, address=host, **options)

            app.listen = listen_on_host
            return app

    bridge = LocalBridge(host=LOCALHOST, **kwargs)
    bridge.web_url = f"http://{url_host(host)}:{bridge.fileserver_port}/static/"
    return bridge


def start(host: str = LOCALHOST) -> tuple[subprocess.Popen[bytes], str, str]:
    """Start the server as a child process serving its page on ``host``; returns (process, zmq_url,
    web_url). Kill the process, close its stdin or end this process to stop it.

    Raises:
        RuntimeError: the server exited before printing its URLs.
    """
    process = subprocess.Popen(
        [sys.executable, "-u", "-m", "sctqp.teleop.local_meshcat_server", "--host", host],
        stdin=subprocess.PIPE,  # its end of file (this process gone) stops the server
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # the terminal's Ctrl-C or a job-control stop is for the session only
    )
    assert process.stdout is not None
    urls: dict[str, str] = {}
    while len(urls) < 2:
        line = process.stdout.readline().decode("utf-8", "replace").strip()
        if not line and process.poll() is not None:
            raise RuntimeError(f"the meshcat server exited early (exit code {process.returncode})")
        key, _, value = line.partition("=")
        if key in ("zmq_url", "web_url"):
            urls[key] = value
    return process, urls["zmq_url"], urls["web_url"]


def _watch_parent(parent: int) -> None:
    """Exit the process at once when stdin reaches end of file or the parent ``parent`` is gone."""

    def read_to_end() -> None:
        try:
            while os.read(0, 4096):
                pass
        except OSError:
            pass
        os._exit(0)

    def poll_parent() -> None:
        while os.getppid() == parent:
            threading.Event().wait(PARENT_POLL)
        os._exit(0)

    threading.Thread(target=read_to_end, name="stdin-end", daemon=True).start()
    threading.Thread(target=poll_parent, name="parent-poll", daemon=True).start()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m sctqp.teleop.local_meshcat_server")
    parser.add_argument("--host", default=LOCALHOST, help="the address the web page listens on")
    args = parser.parse_args(argv)
    _watch_parent(os.getppid())
    bridge = _local_bridge(args.host)
    print(f"zmq_url={bridge.zmq_url}")
    print(f"web_url={bridge.web_url}")
    sys.stdout.flush()
    bridge.run()


if __name__ == "__main__":
    main()
