"""Private network namespaces for multi-process ``udp_multicast`` runs (docs/DESIGN.md §5 recipe).

Processes that talk over ``udp_multicast`` in tests and benchmarks run inside a network namespace
made for them, so no datagram can reach a real link: ``unshare -n`` (needs root or user
namespaces), then ``lo`` up and a veth pair whose both ends stay inside. Plain ``lo`` in a fresh
namespace does not deliver IPv6 multicast; the veth pair does. Duplicate address detection is
switched off in the namespace so the link-local addresses (and with them the multicast routes)
are usable at once instead of after ~2 s.
"""

from __future__ import annotations

import functools
import shutil
import subprocess

_SETUP = (
    "set -e; "
    "sysctl -qw net.ipv6.conf.default.accept_dad=0 net.ipv6.conf.all.accept_dad=0; "
    "ip link set lo up; "
    "ip link add v0 type veth peer name v1; "
    "ip link set v0 up; ip link set v1 up; "
    "for i in $(seq 100); do ip -6 addr show dev v0 | grep -q fe80 && break; sleep 0.02; done; "
    'exec "$@"'
)


def netns_command(argv: list[str]) -> list[str]:
    """``argv`` wrapped to run inside a fresh private network namespace with lo + veth."""
    return ["unshare", "-n", "bash", "-c", _SETUP, "netns", *argv]


@functools.lru_cache(maxsize=1)
def netns_unavailable_reason() -> str | None:
    """None if a private namespace with a veth pair can be made here, else why not."""
    for tool in ("unshare", "ip", "sysctl"):
        if shutil.which(tool) is None:
            return f"{tool} not found (util-linux / iproute2 / procps needed for a private network namespace)"
    try:
        proc = subprocess.run(netns_command(["true"]), capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"cannot create a network namespace: {exc}"
    if proc.returncode != 0:
        return f"cannot create a network namespace (unshare -n + veth): {proc.stderr.strip() or proc.returncode}"
    return None
