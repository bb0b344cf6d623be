"""
Two hosts on one machine: network namespaces joined by a veth pair, and faults on the link.

:class:`TwoHosts` creates the namespaces ``robot`` and ``base`` (their names carry the test
process's id, so that concurrent runs do not meet), joins them by a veth pair with link-local
addresses (169.254.13.1 on the robot, .2 on the base) and removes them again, also after a
failure.  Nothing in them has a route off the machine: DDS inside may multicast
(``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``) and reaches only the other end of the veth, while the
host's own processes keep ``LOCALHOST``.

Faults on the link, set and cleared from the robot's end (each direction alike):

- :meth:`TwoHosts.lose` drops each packet with probability ``p`` (``iptables -m statistic
  --mode random``, INPUT and OUTPUT: netem is not available everywhere);
- :meth:`TwoHosts.link` takes the veth down (an outage) and up again;
- :meth:`TwoHosts.cap` limits the robot's outgoing rate with a token bucket (``tc tbf``).

Fast DDS would take its shared-memory transport between two participants of one machine,
whatever their namespaces, and bypass the veth: :meth:`TwoHosts.env` restricts it to UDPv4.
"""

from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path
import shutil
import subprocess
from typing import Mapping, Sequence

__all__ = ['Host', 'TwoHosts', 'unavailable']

#: The link's subnet: link-local, as two hosts on an ad-hoc wireless link would have.
SUBNET = '169.254.13'
#: The search path for ip, tc and iptables: the caller's, then where Debian keeps them, so
#: that a caller whose PATH lacks the sbin directories (``env -i``, cron) still finds them.
TOOLS_PATH = os.pathsep.join([os.environ.get('PATH', os.defpath), '/usr/sbin', '/sbin'])


@dataclass(frozen=True)
class Host:
    """One end of the link: its namespace, its veth interface and its address."""

    namespace: str
    interface: str
    address: str


def unavailable() -> str | None:
    """Return why network namespaces cannot be made here (None: they can)."""
    if os.geteuid() != 0:
        return 'network namespaces need root (ip netns add)'
    for tool in ('ip', 'tc', 'iptables'):
        if shutil.which(tool, path=TOOLS_PATH) is None:
            return f'{tool} is not installed (apt-get install iproute2 iptables)'
    probe = f'p3at-probe-{os.getpid()}'
    made = subprocess.run(['ip', 'netns', 'add', probe], capture_output=True, text=True,
                          env=_tools_env())
    if made.returncode != 0:
        return f'ip netns add fails here: {made.stderr.strip()}'
    _run('ip', 'netns', 'del', probe)
    return None


def _tools_env(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """Return ``base`` (default: this process's environment) with :data:`TOOLS_PATH`."""
    return dict(os.environ if base is None else base, PATH=TOOLS_PATH)


def _run(*argv: str, check: bool = True) -> subprocess.CompletedProcess:
    """Run one command of ip / tc / iptables; raise with its stderr if it fails."""
    done = subprocess.run(argv, capture_output=True, text=True, timeout=30, env=_tools_env())
    if check and done.returncode != 0:
        raise RuntimeError(f'{" ".join(argv)}: {done.stderr.strip()}')
    return done


class TwoHosts:
    """The namespaces and the veth of the module text (a context manager)."""

    def __init__(self) -> None:
        """Name the two hosts after this process; nothing is created before ``__enter__``."""
        tag = os.getpid()
        self.robot = Host(f'p3at-robot-{tag}', f'p3r{tag}', f'{SUBNET}.1')
        self.base = Host(f'p3at-base-{tag}', f'p3b{tag}', f'{SUBNET}.2')

    def __enter__(self) -> TwoHosts:
        """Create both namespaces, the veth pair between them, and bring everything up."""
        try:
            for host in (self.robot, self.base):
                _run('ip', 'netns', 'add', host.namespace)
            _run('ip', 'link', 'add', self.robot.interface, 'netns', self.robot.namespace,
                 'type', 'veth', 'peer', 'name', self.base.interface,
                 'netns', self.base.namespace)
            for host in (self.robot, self.base):
                self._ip(host, 'addr', 'add', f'{host.address}/24', 'dev', host.interface)
                self._ip(host, 'link', 'set', 'lo', 'up')
                self._ip(host, 'link', 'set', host.interface, 'up')
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        """Remove both namespaces (and with them the veth pair)."""
        self.close()

    def close(self) -> None:
        """Remove whatever of the namespaces exists (idempotent)."""
        for host in (self.robot, self.base):
            _run('ip', 'netns', 'del', host.namespace, check=False)

    @staticmethod
    def _ip(host: Host, *argv: str) -> None:
        _run('ip', '-n', host.namespace, *argv)

    def peer(self, host: Host) -> Host:
        """Return the other end of the link."""
        return self.base if host == self.robot else self.robot

    def env(self, host: Host, base: Mapping[str, str]) -> dict[str, str]:
        """
        Return ``base`` for a process on ``host``: discovery on the link, UDP only.

        ``ROS_STATIC_PEERS`` names the peer's address, so that discovery does not rest on
        multicast alone (a wireless link may filter it).
        """
        return dict(_tools_env(base), ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET',
                    ROS_STATIC_PEERS=self.peer(host).address,
                    FASTDDS_BUILTIN_TRANSPORTS='UDPv4')

    def popen(self, host: Host, argv: Sequence[str], env: Mapping[str, str], log: Path,
              ) -> subprocess.Popen:
        """Start ``argv`` on ``host`` (its output into ``log``); ``ip netns exec`` execs it."""
        out = open(log, 'wb')
        try:
            return subprocess.Popen(['ip', 'netns', 'exec', host.namespace, *argv],
                                    stdout=out, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, env=self.env(host, env))
        finally:
            out.close()  # the child holds its own descriptor

    def _iptables(self, action: str, chain: str, probability: float) -> None:
        side = '-i' if chain == 'INPUT' else '-o'
        _run('ip', 'netns', 'exec', self.robot.namespace, 'iptables', action, chain, side,
             self.robot.interface, '-m', 'statistic', '--mode', 'random', '--probability',
             f'{probability:.4f}', '-j', 'DROP')

    def lose(self, probability: float) -> None:
        """Drop each packet on the link, either way, with ``probability`` (0: none)."""
        for chain in ('INPUT', 'OUTPUT'):
            _run('ip', 'netns', 'exec', self.robot.namespace, 'iptables', '-F', chain)
            if probability > 0.0:
                self._iptables('-A', chain, probability)

    def link(self, up: bool) -> None:
        """Take the robot's end of the link down (an outage) or up again."""
        self._ip(self.robot, 'link', 'set', self.robot.interface, 'up' if up else 'down')

    def sent_bytes(self, host: Host) -> int:
        """Return the bytes ``host`` has sent on the link so far."""
        return int(_run('ip', 'netns', 'exec', host.namespace, 'cat',
                        f'/sys/class/net/{host.interface}/statistics/tx_bytes').stdout)

    def cap(self, kbit: float | None) -> None:
        """Limit the robot's outgoing rate to ``kbit`` kbit/s (token bucket); None: no limit."""
        _run('tc', '-n', self.robot.namespace, 'qdisc', 'del', 'dev', self.robot.interface,
             'root', check=False)
        if kbit is not None:
            _run('tc', '-n', self.robot.namespace, 'qdisc', 'add', 'dev',
                 self.robot.interface, 'root', 'tbf', 'rate', f'{kbit:g}kbit',
                 'burst', '16kb', 'latency', '100ms')
