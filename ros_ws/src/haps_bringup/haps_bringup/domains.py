"""A private ROS_DOMAIN_ID per run, so concurrent runs on one host never meet.

The user's ``ROS_DOMAIN_ID`` is kept when set. Otherwise a run leases a free id: an exclusive ``flock`` on
``<tmp>/haps_ros_domains/<id>.lock``, held until the lease is released or the process ends (the kernel
drops the lock of a dead process, so a crashed run frees its id). Ids come from 10-101, the range Fast DDS
maps to distinct ports; the search starts at an id derived from the process id, so parallel runs rarely
even try the same one.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path

FIRST_ID, LAST_ID = 10, 101
LOCK_DIR = Path(tempfile.gettempdir()) / "haps_ros_domains"


class DomainLease:
    """One domain id, held until ``release()`` (or process exit)."""

    def __init__(self, domain_id: int, lock_fd: int | None):
        self.domain_id = domain_id
        self._fd = lock_fd

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> DomainLease:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def lease_domain(respect_environment: bool = True) -> DomainLease:
    """The user's ROS_DOMAIN_ID if set (and ``respect_environment``), else a free id from 10-101."""
    given = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if respect_environment and given:
        if not given.isdigit() or not 0 <= int(given) <= 232:
            raise ValueError(f"ROS_DOMAIN_ID: {given!r} is not a domain id (0-232)")
        return DomainLease(int(given), None)
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    span = LAST_ID - FIRST_ID + 1
    start = os.getpid() % span
    for k in range(span):
        domain_id = FIRST_ID + (start + k) % span
        fd = os.open(LOCK_DIR / f"{domain_id}.lock", os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            continue
        return DomainLease(domain_id, fd)
    raise RuntimeError(f"no free ROS domain id in {FIRST_ID}-{LAST_ID} (locks in {LOCK_DIR})")
