"""The token check of the handshake, and the brake on guessing it.

Why it is built this way:

- The token is compared in constant time (hmac.compare_digest), so the time a
  refusal takes tells nothing about how much of a guess was right.
- Every wrong token makes the next check wait longer: FIRST_DELAY_S after the
  first, doubling per wrong token up to MAX_DELAY_S, and the refusal itself is
  sent only after that delay. The brake is global, not per address: the brick
  has one controller, and an attacker on the network may have many addresses.
  Checks are also spaced by the delay when they arrive in parallel (the next
  delay: even at a calm gate, FIRST_DELAY_S apart); one that would have to
  queue longer than MAX_DELAY_S is refused as ``throttled`` without its token
  being looked at. So guessing runs at one try per
  MAX_DELAY_S however many connections are opened, where it was 1,500 per second.
- The brake forgets after FORGET_AFTER_S without a wrong token. A right token
  is not refused for earlier wrong ones, only made to wait its turn (at most
  MAX_DELAY_S), so the server still connects after a typo; only while guesses
  keep arriving in parallel can it be throttled too (the server retries).
- A burst of wrong tokens is logged once when it starts and once, with its
  count, when it is over, not once per attempt: a flood must not fill the journal.

Python 3.5, standard library only.
"""

import hmac
import logging
import threading
import time

log = logging.getLogger("ev3_agent")

FIRST_DELAY_S = 0.25
"""The wait after the first wrong token: a typo costs a quarter of a second."""
MAX_DELAY_S = 4.0
"""The longest wait; below the server's 5 s for the answer to its hello."""
FORGET_AFTER_S = 60.0
"""A burst ends, and the delay starts again from nothing, after this long without a wrong token."""

ACCEPTED = "accepted"
WRONG = "wrong"
THROTTLED = "throttled"
"""Too many checks already waiting: refused without looking at the token."""


def failure_delay_s(failures):
    """The wait after ``failures`` wrong tokens in a row: 0, 0.25, 0.5, 1, 2, 4, 4, ... s."""
    if failures < 1:
        return 0.0
    return min(FIRST_DELAY_S * 2.0 ** min(failures - 1, 30), MAX_DELAY_S)


class TokenGate(object):
    """Checks hello tokens against ``token`` and slows down wrong ones (see the module docstring).

    ``clock_s`` and ``sleep`` are time.monotonic and time.sleep, replaceable for tests.
    """

    def __init__(self, token, clock_s=time.monotonic, sleep=time.sleep):
        self._token = token.encode("utf-8")
        self._clock_s = clock_s
        self._sleep = sleep
        self._lock = threading.Lock()
        self._failures = 0  # wrong tokens in the current burst
        self._throttled = 0  # attempts refused unchecked in the current burst
        self._peers = set()  # addresses of the current burst, for its log line
        self._last_failure_s = None
        self._next_check_s = 0.0  # no check before this time

    @property
    def failures(self):
        """Wrong tokens in the current burst (0 once it is forgotten)."""
        self.forget_expired()
        with self._lock:
            return self._failures

    def forget_expired(self):
        """End a burst that is over; the accept loop calls it, so its log line comes on time."""
        with self._lock:
            self._forget_locked(self._clock_s())

    def check(self, token, peer):
        """ACCEPTED, WRONG or THROTTLED for the ``token`` of a hello from ``peer`` (host, port).

        Blocks: for the check's turn, and after a wrong token for its delay.
        """
        wait_s = self._reserve(self._clock_s())
        if wait_s is None:
            return THROTTLED
        if wait_s > 0:
            self._sleep(wait_s)
        if hmac.compare_digest(token.encode("utf-8"), self._token):
            return ACCEPTED
        self._sleep(self._record_failure(self._clock_s(), peer))
        return WRONG

    def _reserve(self, now_s):
        """Seconds until this check's turn, taking it; None if that is beyond MAX_DELAY_S."""
        with self._lock:
            self._forget_locked(now_s)
            start_s = max(now_s, self._next_check_s)
            if start_s - now_s > MAX_DELAY_S:
                self._throttled += 1
                return None
            # Spaced as if this one were wrong too: a burst of parallel guesses at a calm
            # gate is checked a quarter of a second apart, not all at once.
            self._next_check_s = start_s + failure_delay_s(self._failures + 1)
            return start_s - now_s

    def _record_failure(self, now_s, peer):
        """Count a wrong token; returns how long to wait before refusing it."""
        with self._lock:
            self._forget_locked(now_s)
            self._failures += 1
            self._last_failure_s = now_s
            if len(self._peers) < 8:
                self._peers.add(peer[0] if isinstance(peer, tuple) else str(peer))
            delay_s = failure_delay_s(self._failures)
            self._next_check_s = max(self._next_check_s, now_s + delay_s)
            wait_s = self._next_check_s - now_s
            first = self._failures == 1
        if first:
            log.warning(
                "wrong token from %s; further tries are slowed down (%g s, doubling to %g s) "
                "and logged once the burst is over",
                peer[0] if isinstance(peer, tuple) else peer,
                FIRST_DELAY_S,
                MAX_DELAY_S,
            )
        return wait_s

    def _forget_locked(self, now_s):
        """End the burst after FORGET_AFTER_S without a wrong token, logging what it was."""
        if self._last_failure_s is None or now_s - self._last_failure_s < FORGET_AFTER_S:
            return
        log.warning(
            "a burst of %d wrong tokens (%d more refused unchecked) from %s is over",
            self._failures,
            self._throttled,
            ", ".join(sorted(self._peers)),
        )
        self._failures = 0
        self._throttled = 0
        self._peers = set()
        self._last_failure_s = None
