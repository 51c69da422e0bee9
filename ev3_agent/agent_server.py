"""The agent's server: commands in, the motors driven one command at a time, the safety stop.

Why it is built this way (docs/ev3_protocol.md has the wire format; the
connections, sequence numbers and telemetry replay are agent_channel's):

- Every command's numbers are checked against agent_protocol's limits before
  anything is queued; one out of range is answered ``out_of_range`` naming the
  bound, and nothing moves.
- Commands run one after the other on a worker thread, so a move and a turn are
  never mixed; ``stop`` and ``drive`` pre-empt whatever runs or waits.
  ``status`` moves nothing and is answered at once.
- Safety: the motors stop the moment the connection drops, when nothing valid
  arrives within ``deadman_s`` while anything moves, and on any exception. A
  generation counter cancels every command that was queued before a stop, so a
  command dequeued just before a disconnect cannot start the motors after it.
- Encoder samples go out at ``telemetry_hz`` while the wheels turn, and at the
  start and end of every command, so the server's odometry sees each arc apart.

The hardware is a hardware_base.Hardware (hardware_ev3dev on the brick,
hardware_sim on the simulator); the wheel kinematics are agent_kinematics'.

Python 3.5, standard library only.
"""

import logging
import queue
import threading
import time

import agent_kinematics
import agent_protocol
from agent_channel import AgentChannel

log = logging.getLogger("ev3_agent")

DEADMAN_CHECK_PERIOD_S = 0.05
"""How often the dead-man is checked while anything moves; bounds the reaction to its expiry."""


class Agent(object):
    """Serves one controller at a time and drives ``hardware`` on its behalf."""

    def __init__(self, hardware, config):
        self.hardware = hardware
        self.config = config
        self.deadman_s = float(config["deadman_s"])
        self._telemetry_period_s = 1.0 / float(config["telemetry_hz"])
        self._state_lock = threading.RLock()  # taken before the channel's telemetry lock
        self._generation = 0
        self._driving = False
        self._command_moving = False  # a move or rotate runs the wheels
        self._scanning = False  # the turret turns
        self._commands = queue.Queue()  # (generation, command); None ends the worker
        self._shutdown = threading.Event()
        self._threads = []
        self.channel = AgentChannel(
            config,
            hardware_name=hardware.name,
            clock_s=hardware.clock_s,
            guard=self._state_lock,
            shutdown=self._shutdown,
            motion_active=self.motion_active,
            stop_motors=self.emergency_stop,
            on_command=self._accept_command,
        )

    # --- lifecycle -----------------------------------------------------------------------

    def bind(self, host, port):
        """Open the listening socket; returns the port (pass 0 for a free one)."""
        return self.channel.bind(host, port)

    def serve_forever(self):
        """Accept connections until shutdown(); each is served on its own thread."""
        if not self.channel.listening:
            self.bind(self.config["host"], self.config["port"])
        for target in (self._worker_loop, self._ticker_loop):
            thread = threading.Thread(target=target, name=target.__name__)
            thread.daemon = True
            thread.start()
            self._threads.append(thread)
        try:
            self.channel.serve_forever()
        finally:
            self._safe_stop()

    def shutdown(self):
        """Stop serving: motors off, connections closed, threads told to end."""
        self._shutdown.set()
        self.emergency_stop("shutdown")
        self.channel.close()
        self._commands.put(None)

    # --- safety --------------------------------------------------------------------------

    def motion_active(self):
        """Whether any motor may be turning: then the dead-man applies."""
        return self._driving or self._command_moving or self._scanning

    def _safe_stop(self):
        try:
            self.hardware.stop()
        except Exception:  # a stop must never take the agent down
            log.exception("hardware.stop failed")

    def emergency_stop(self, reason):
        """Stop the motors now and cancel every running or queued command."""
        with self._state_lock:
            self._generation += 1
            was_moving = self.motion_active()
            self._driving = False
            self._safe_stop()
        if was_moving:
            log.warning("motors stopped: %s", reason)
            self.channel.publish({"type": "stopped", "reason": reason})
            self._publish_odom()

    def _ticker_loop(self):
        """Encoder samples while anything moves, and the dead-man check."""
        next_sample_s = time.monotonic()
        while not self._shutdown.is_set():
            time.sleep(min(DEADMAN_CHECK_PERIOD_S, self._telemetry_period_s))
            try:
                if not self.motion_active():
                    continue
                with self._state_lock:  # the channel's guard: no new controller meanwhile
                    now = time.monotonic()
                    silence_s = self.channel.controller_silence_s(now)
                    if silence_s is None:
                        self.emergency_stop("disconnect")
                        continue
                    if silence_s > self.deadman_s:
                        self.emergency_stop("deadman")
                        continue
                wheels_turning = self._driving or self._command_moving
                if wheels_turning and now >= next_sample_s:
                    next_sample_s = now + self._telemetry_period_s
                    self._publish_odom()
            except Exception:
                log.exception("ticker")
                self.emergency_stop("error")

    # --- telemetry -----------------------------------------------------------------------

    def _publish_odom(self):
        self.channel.publish_reading(self._read_odom)

    def _read_odom(self):
        try:
            left, right = self.hardware.encoder_counts()
            message = {"type": "odom", "t": self.hardware.clock_s(), "counts": [left, right]}
            message.update(self.hardware.odom_extras())
        except Exception as error:
            log.exception("reading the encoders failed")
            message = {"type": "error", "code": "hardware", "message": str(error)}
        return message

    # --- commands in ---------------------------------------------------------------------

    def _accept_command(self, message):
        """A new command from the channel: refused, answered now, or queued for the worker."""
        seq = message["seq"]
        problem = self._out_of_range(message)
        if problem:
            self.channel.publish(
                {"type": "error", "code": "out_of_range", "message": problem, "seq": seq}
            )
            return
        kind = message["type"]
        if kind == "status":  # moves nothing: answered now, not after a running scan
            self._run_status(message)
            return
        with self._state_lock:
            if kind in ("stop", "drive"):
                self._generation += 1  # pre-empt: cancels what runs and what waits
                if kind == "stop":
                    self._driving = False
                    self._safe_stop()
            generation = self._generation
        self._commands.put((generation, message))

    def _out_of_range(self, message):
        """Why a command must not run (a sentence naming the bound), or None.

        The bounds are agent_protocol's: every number finite and within its limit, the
        wheels within max_wheel_speed_deg_per_s, a move or turn over within
        MAX_COMMAND_DURATION_S (a tiny speed would otherwise run the motors for years).
        """
        limit = float(self.config["max_wheel_speed_deg_per_s"])
        problem = agent_protocol.bound_problem(message, limit)
        if problem:
            return problem
        kind = message["type"]
        if kind not in ("move", "rotate"):
            return None
        if kind == "move":
            speed = agent_kinematics.move_wheel_speed_deg_per_s(message, self.config)
            what = "move"
        else:
            speed = agent_kinematics.rotate_wheel_speed_deg_per_s(message, self.config)
            what = "turn"
        if speed > limit:
            return "the %s needs %g deg/s of wheel speed; the limit is %g deg/s" % (
                what,
                speed,
                limit,
            )
        _, _, degrees = agent_kinematics.wheel_plan(message, self.config)
        if degrees == 0:
            duration_s = 0.0
        elif speed > 0:
            duration_s = degrees / speed
        else:  # a speed so small it underflowed to zero
            duration_s = float("inf")
        if duration_s > agent_protocol.MAX_COMMAND_DURATION_S:
            return "the %s would take %.0f s at that speed; the limit is %g s" % (
                what,
                duration_s,
                agent_protocol.MAX_COMMAND_DURATION_S,
            )
        return None

    # --- the worker ----------------------------------------------------------------------

    def _worker_loop(self):
        while not self._shutdown.is_set():
            item = self._commands.get()
            if item is None:
                return
            generation, command = item
            seq = command["seq"]

            def cancelled(generation=generation):
                return generation != self._generation

            if cancelled():
                self.channel.publish(
                    {"type": "error", "code": "cancelled", "seq": seq, "message": "pre-empted"}
                )
                continue
            try:
                self._run(command, cancelled)
            except Exception as error:
                log.exception("command %s failed", command["type"])
                with self._state_lock:
                    self._generation += 1
                    self._driving = False
                    self._safe_stop()
                self.channel.publish(
                    {"type": "error", "code": "hardware", "seq": seq, "message": str(error)}
                )
            finally:
                self._command_moving = self._scanning = False

    def _done(self, command, result="completed"):
        left, right = self.hardware.encoder_counts()
        self.channel.publish(
            {
                "type": "done",
                "seq": command["seq"],
                "command": command["type"],
                "result": result,
                "counts": [left, right],
                "t": self.hardware.clock_s(),
            }
        )

    def _end_drive(self):
        """A drive runs until the next command: stop it and take the sample that ends its arc."""
        with self._state_lock:
            if not self._driving:
                return
            self._driving = False
            self._safe_stop()
        self._publish_odom()

    def _run(self, command, cancelled):
        kind = command["type"]
        if kind == "status":
            self._run_status(command)
        elif kind == "stop":
            self._end_drive()
            self._safe_stop()
            self._done(command)
        elif kind == "drive":
            self._drive(command, cancelled)
        elif kind in ("move", "rotate"):
            self._end_drive()
            left, right, degrees = agent_kinematics.wheel_plan(command, self.config)
            self._publish_odom()
            self._command_moving = True
            try:
                result = self.hardware.run_for_degrees(
                    left, right, degrees, cancelled, self._state_lock
                )
            finally:
                self._command_moving = False
            self._publish_odom()
            self._done(command, result)
        elif kind == "scan":
            self._end_drive()
            self._scanning = True
            try:
                scan = self.hardware.scan(cancelled, self._state_lock)
            finally:
                self._scanning = False
            if scan is None:
                self.channel.publish(
                    {
                        "type": "error",
                        "code": "cancelled",
                        "seq": command["seq"],
                        "message": "scan interrupted",
                    }
                )
                return
            scan.update({"type": "scan", "seq": command["seq"], "unit": self._scan_unit()})
            self.channel.publish(scan)

    def _run_status(self, command):
        try:
            status = self.hardware.status()
        except Exception as error:
            log.exception("status failed")
            self.channel.publish(
                {"type": "error", "code": "hardware", "seq": command["seq"], "message": str(error)}
            )
            return
        status.update({"type": "status", "seq": command["seq"], "hardware": self.hardware.name})
        self.channel.publish(status)

    def _scan_unit(self):
        return "proximity" if self.config["sensor"] == "ir" else "cm"

    def _drive(self, command, cancelled):
        left = float(command["left_deg_per_s"])
        right = float(command["right_deg_per_s"])
        self._publish_odom()  # the speeds change here: this sample ends the previous arc
        with self._state_lock:
            if cancelled():
                result = "cancelled"
            elif left == 0.0 and right == 0.0:
                self._driving = False
                self._safe_stop()
                result = "completed"
            else:
                self.hardware.drive(left, right)
                self._driving = True
                result = "completed"
        self._done(command, result)
