"""Which EV3 agents a session may connect to, and how fast tokens may be tried on them.

An EV3 session names a host and port; the server connects there and sends its hello with
the agent's token. Unchecked, that makes the web API a probe of the server's network
(what answers where) and a fast way to guess an agent's token. So (docs/security.md,
"The robot link"):

- The host is resolved once, and every address it resolves to must lie in an allowed
  network (``serve --ev3-networks``; by default loopback, link-local and the private
  ranges, where bricks are), else the session is refused with one sentence that names the
  rule and the flag. The link then connects to those checked addresses only and never
  resolves the name again: a second answer could point elsewhere (DNS rebinding).
- Whatever goes wrong before an agent answers (refused, timed out, reset, a foreign
  banner, not JSON, closed during the handshake) reads the same to the client; the detail
  goes to the server log. What an agent answers (a wrong token, busy with another
  controller, another version) is said in one sentence each, with what to do.
- Connection attempts to one host run one at a time (another answers 429), and after the
  n-th wrong token in a row for a host the answer waits min(0.5 s * 2**(n-1), 8 s): one
  guess per 8 s however many requests are sent, while a right token after a typo still
  connects at once. The count is forgotten after a right token or 10 minutes without a
  wrong one.
"""

from __future__ import annotations

import ipaddress
import logging
import socket
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from backend.links.base import LinkError
from backend.links.ev3_link import (
    AgentBusyError,
    AgentRefusedError,
    AgentUnreachableError,
    AuthenticationError,
    IncompatibleAgentError,
    SocketAddress,
)
from backend.service.errors import ServiceError

log = logging.getLogger(__name__)

IPNetwork = ipaddress.IPv4Network | ipaddress.IPv6Network
IPAddress = ipaddress.IPv4Address | ipaddress.IPv6Address
Resolver = Callable[[str, int], Sequence[tuple[Any, ...]]]
"""getaddrinfo for TCP: (family, type, proto, canonname, sockaddr) tuples for host and port."""

NETWORKS_FLAG = "--ev3-networks"
DEFAULT_EV3_NETWORKS: tuple[str, ...] = (
    "127.0.0.0/8",  # this machine: an agent on the simulator
    "::1/128",
    "169.254.0.0/16",  # link-local: a brick over USB or Bluetooth
    "fe80::/10",
    "10.0.0.0/8",  # private ranges: a brick on the local Wi-Fi
    "172.16.0.0/12",
    "192.168.0.0/16",
    "fc00::/7",
)
MAX_HOST_CHARS = 253  # the longest DNS name
FIRST_WRONG_TOKEN_DELAY_S = 0.5
MAX_WRONG_TOKEN_DELAY_S = 8.0
FORGET_WRONG_TOKENS_AFTER_S = 600.0


def parse_networks(texts: Iterable[str]) -> tuple[IPNetwork, ...]:
    """CIDR texts as networks (host bits ignored: 192.168.1.7/24 is 192.168.1.0/24);
    ValueError naming the flag for one that is not a network."""
    networks: list[IPNetwork] = []
    for text in texts:
        try:
            networks.append(ipaddress.ip_network(text.strip(), strict=False))
        except ValueError:
            raise ValueError(
                f"{NETWORKS_FLAG}: {text!r} is not a network; give CIDRs such as "
                "192.168.0.0/16 or fe80::/10"
            ) from None
    return tuple(networks)


def unreachable_text(host: str, port: int) -> str:
    """The one answer for every connection attempt that no agent answered."""
    return (
        f"cannot reach an EV3 agent at {host}:{port} (is ev3_agent.py running there, and are "
        "the address and port right?)"
    )


def busy_text(host: str, port: int, holder: str | None = None) -> str:
    """The answer when the agent has another controller; ``holder``: the session of this
    server that holds it, when one does."""
    if holder is not None:
        return (
            f"the EV3 agent at {host}:{port} is busy: session {holder} of this server is "
            "connected to it; stop or delete that session, then connect again"
        )
    return (
        f"the EV3 agent at {host}:{port} is busy with another controller (another server, or "
        "a program on the brick); stop that one, then connect again"
    )


def wrong_token_text(host: str, port: int, delay_s: float) -> str:
    """The answer to a wrong token, with the wait the brake put before it."""
    return (
        f"the EV3 agent at {host}:{port} refused the token; enter the one the agent was "
        f"started with (its --token or EV3_AGENT_TOKEN), and mind that wrong tokens for {host} "
        f"are answered ever more slowly (this one after {delay_s:g} s)"
    )


def refused_text(host: str, port: int, error: AgentRefusedError) -> str:
    """The answer to the agent's other refusals of the hello, each in its own words."""
    where = f"{host}:{port}"
    if error.code == "version_mismatch":
        return (
            f"the EV3 agent at {where} speaks another protocol version ({error.detail}); run "
            "the ev3_agent that comes with this server"
        )
    if error.code == "throttled":
        return (
            f"the EV3 agent at {where} is slowing down wrong tokens and turned this attempt "
            "away; wait a few seconds, then connect again with the right token"
        )
    if error.code == "timeout":
        return (
            f"the EV3 agent at {where} did not get the hello in time; check the network to "
            "the brick, then connect again"
        )
    return (
        f"the EV3 agent at {where} refused the connection ({error.code}: {error.detail}); "
        "check its log on the brick"
    )


@dataclass(frozen=True)
class RobotTarget:
    """A host and port the rule allowed, with the addresses checked: the only ones to use."""

    host: str  # as the session named it, for messages
    port: int
    addresses: tuple[SocketAddress, ...]

    @property
    def ips(self) -> frozenset[str]:
        """The addresses without port: what the wrong-token brake counts by."""
        return frozenset(str(sockaddr[0]) for _, sockaddr in self.addresses)


def _resolve_tcp(host: str, port: int) -> Sequence[tuple[Any, ...]]:
    return socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, proto=socket.IPPROTO_TCP)


class RobotTargets:
    """The networks rule and the wrong-token brake, for the session manager (module docstring)."""

    def __init__(
        self,
        networks: Iterable[str],
        *,
        resolve: Resolver = _resolve_tcp,
        brake: WrongTokenBrake | None = None,
    ) -> None:
        self.networks = parse_networks(networks)
        self._resolve = resolve
        self.brake = brake if brake is not None else WrongTokenBrake()

    def check(self, host: str, port: int) -> RobotTarget:
        """The target, resolved once; ServiceError 422 unless every address is allowed."""
        if len(host) > MAX_HOST_CHARS:
            raise ServiceError(
                422, f"host is {len(host)} characters long; a DNS name has at most {MAX_HOST_CHARS}"
            )
        try:
            infos = self._resolve(host, port)
        except (OSError, UnicodeError, ValueError):
            raise ServiceError(
                422,
                f"{host} does not resolve to an address; give the brick's IP address or a name "
                "this server can resolve",
            ) from None
        addresses: list[SocketAddress] = []
        for family, _type, _proto, _name, sockaddr in infos:
            if family not in (socket.AF_INET, socket.AF_INET6):
                raise ServiceError(422, self._refusal(host))
            address = (socket.AddressFamily(family), tuple(sockaddr))
            if address not in addresses:
                addresses.append(address)
        if not addresses or not all(self.allows(str(a[1][0])) for a in addresses):
            raise ServiceError(422, self._refusal(host))
        return RobotTarget(host, port, tuple(addresses))

    def allows(self, address: str) -> bool:
        """Whether an IP address lies in an allowed network (an IPv4-mapped IPv6 address
        counts as the IPv4 address it maps)."""
        try:
            ip: IPAddress = ipaddress.ip_address(address)
        except ValueError:
            return False
        if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
            ip = ip.ipv4_mapped
        return any(ip in network for network in self.networks)

    def _refusal(self, host: str) -> str:
        allowed = ", ".join(str(n) for n in self.networks) or "none"
        return (
            f"EV3 sessions connect only to addresses in the server's allowed networks, and "
            f"{host} is not one (every address it resolves to must lie in: {allowed}); the "
            f"server's operator sets them with serve {NETWORKS_FLAG} CIDR,..."
        )

    @contextmanager
    def connecting(
        self, target: RobotTarget, holder: Callable[[], str | None] = lambda: None
    ) -> Iterator[None]:
        """Around opening the link to ``target``: one attempt per host at a time, wrong
        tokens answered ever more slowly, and the link's errors as the client should see
        them, one sentence each that names the cause and what to do (ServiceError 502; 429
        while another attempt on the host runs). ``holder()``: the id of a session of this
        server connected to the target, named when the agent is busy."""
        host, port = target.host, target.port
        self.brake.enter(target.ips, target.host)
        accepted = False
        try:
            yield
            accepted = True
        except AuthenticationError as error:
            if error.code != "bad_token":
                raise ServiceError(502, refused_text(host, port, error)) from None
            delay_s = self.brake.wrong_token(target.ips)
            raise ServiceError(502, wrong_token_text(host, port, delay_s)) from None
        except AgentBusyError:
            raise ServiceError(502, busy_text(host, port, holder())) from None
        except AgentRefusedError as error:
            raise ServiceError(502, refused_text(host, port, error)) from None
        except IncompatibleAgentError as error:
            raise ServiceError(
                502,
                f"the EV3 agent at {host}:{port} cannot be used: its {error.problem}; "
                f"{error.remedy}",
            ) from None
        except AgentUnreachableError as error:
            log.warning("EV3 session not opened: %s", error)  # the detail, for the operator only
            raise ServiceError(502, unreachable_text(host, port)) from None
        except LinkError as error:
            log.warning("EV3 session not opened: %s", error)
            raise ServiceError(
                502, f"the EV3 agent at {host}:{port} cannot be used ({error}); try again"
            ) from None
        finally:
            self.brake.leave(target.ips, accepted=accepted)


class WrongTokenBrake:
    """Per host: one connection attempt at a time, and wrong tokens answered ever later.

    ``clock`` and ``sleep`` are time.monotonic and time.sleep, replaceable for tests.
    """

    def __init__(
        self,
        first_delay_s: float = FIRST_WRONG_TOKEN_DELAY_S,
        max_delay_s: float = MAX_WRONG_TOKEN_DELAY_S,
        forget_after_s: float = FORGET_WRONG_TOKENS_AFTER_S,
        *,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.first_delay_s = first_delay_s
        self.max_delay_s = max_delay_s
        self.forget_after_s = forget_after_s
        self._clock = clock
        self._sleep = sleep
        self._lock = threading.Lock()
        self._busy: set[str] = set()  # hosts with an attempt under way
        self._wrong: dict[str, tuple[int, float]] = {}  # host -> (wrong tokens in a row, last)

    def delay_s(self, wrong_in_a_row: int) -> float:
        """The wait before answering the n-th wrong token in a row: 0.5, 1, 2, 4, 8, 8, ... s."""
        if wrong_in_a_row < 1:
            return 0.0
        return min(self.first_delay_s * 2.0 ** min(wrong_in_a_row - 1, 30), self.max_delay_s)

    def enter(self, hosts: frozenset[str], shown: str) -> None:
        """Claim the hosts for one attempt; ServiceError 429 if one is being tried already."""
        with self._lock:
            if hosts & self._busy:
                raise ServiceError(
                    429,
                    f"a connection to {shown} is being made already; EV3 connections to a host "
                    "are made one at a time, so try again when it has answered",
                )
            self._busy |= hosts

    def leave(self, hosts: frozenset[str], *, accepted: bool) -> None:
        """Release the hosts; a right token forgets their wrong ones."""
        with self._lock:
            self._busy -= hosts
            if accepted:
                for host in hosts:
                    self._wrong.pop(host, None)

    def wrong_token(self, hosts: frozenset[str]) -> float:
        """Count a wrong token against the hosts and wait before the answer; returns the wait.

        The caller still holds the hosts (between enter and leave), so no other attempt on
        them runs meanwhile: the wait bounds the rate of guesses."""
        with self._lock:
            now = self._clock()
            self._wrong = {
                h: entry for h, entry in self._wrong.items() if now - entry[1] < self.forget_after_s
            }
            count = 1 + max((self._wrong.get(h, (0, now))[0] for h in hosts), default=0)
            for host in hosts:
                self._wrong[host] = (count, now)
        delay_s = self.delay_s(count)
        log.warning("wrong EV3 agent token for %s (%d in a row)", ", ".join(sorted(hosts)), count)
        self._sleep(delay_s)
        return delay_s
