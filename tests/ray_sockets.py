"""The loopback check of Ray's sockets (the Ray tests' suite is helpers.make_suite).

The tests start Ray on loopback only (``node_ip="127.0.0.1"``, which makes
``neubtf_mi.jobs.ray_backend.import_ray`` set ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``
before Ray is imported). :func:`loopback_violations` checks it: every TCP socket
of this process, its descendants (the Ray processes it started) and every
process named like a Ray process must listen on, and talk to, loopback
addresses only. It reads ``/proc/net/tcp{,6}`` itself, so it needs no ``ss``.
"""

from __future__ import annotations

import ipaddress
import os
from pathlib import Path

RAY_NAMES = ("ray::", "raylet", "gcs_server")


def _processes() -> dict[int, tuple[int, str]]:
    """``{pid: (ppid, name)}`` of every process (from /proc/<pid>/stat)."""
    procs = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            cmd = (d / "cmdline").read_bytes().split(b"\0")[0].decode(errors="replace")
        except OSError:
            continue
        name = stat[stat.index("(") + 1:stat.rindex(")")]
        ppid = int(stat[stat.rindex(")") + 2:].split()[1])
        procs[int(d.name)] = (ppid, cmd if cmd.startswith("ray::") else name)
    return procs


def ray_pids() -> set[int]:
    """This process, its descendants and every Ray-named process."""
    procs = _processes()
    mine = {os.getpid()}
    grew = True
    while grew:
        new = {p for p, (pp, _) in procs.items() if pp in mine and p not in mine}
        mine |= new
        grew = bool(new)
    return mine | {p for p, (_, n) in procs.items() if n.startswith(RAY_NAMES)}


def _addr(hex_addr: str):
    ip, port = hex_addr.split(":")
    raw = bytes.fromhex(ip)
    if len(raw) == 4:
        return ipaddress.IPv4Address(raw[::-1]), int(port, 16)
    # IPv6 in /proc: four 32-bit words, each in host (little-endian) order.
    words = b"".join(raw[i:i + 4][::-1] for i in range(0, 16, 4))
    a = ipaddress.IPv6Address(words)
    return (a.ipv4_mapped or a), int(port, 16)


def loopback_violations() -> list[str]:
    """Sockets of :func:`ray_pids` bound to, or connected to, a non-loopback address
    (a wildcard 0.0.0.0 / :: listener counts: it accepts every interface)."""
    inodes = {}
    for pid in ray_pids():
        try:
            for fd in Path(f"/proc/{pid}/fd").iterdir():
                link = os.readlink(fd)
                if link.startswith("socket:["):
                    inodes[link[8:-1]] = pid
        except OSError:
            continue
    bad = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            f = line.split()
            local, remote, state, inode = f[1], f[2], f[3], f[9]
            if inode not in inodes:
                continue
            (lip, lport), (rip, rport) = _addr(local), _addr(remote)
            listen = state == "0A"
            ok = lip.is_loopback and (listen or rip.is_loopback)
            if not ok:
                bad.append(f"pid {inodes[inode]}: {'LISTEN' if listen else 'CONN'} "
                           f"{lip}:{lport} -> {rip}:{rport}")
    return bad
