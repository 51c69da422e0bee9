"""The agent's hardware interface: what agent_server needs from the motors and the sensor.

Two implementations: hardware_ev3dev.EV3DevHardware (the brick, through
python-ev3dev2) and hardware_sim.SimHardware (the project's simulator). The
server drives them from several threads, so each method says which guarantees
it must keep; the safety stop depends on them.
Python 3.5, standard library only.
"""


class Hardware(object):
    """Two driven wheels with tacho encoders and a range sensor on a turret; every method
    raises NotImplementedError here."""

    name = None
    """What the welcome and status messages call this hardware: "ev3dev", "sim"."""

    def clock_s(self):
        """The robot's clock in seconds (``t`` in every message): since start, or simulated."""
        raise NotImplementedError

    def encoder_counts(self):
        """The drive motors' tacho counts, (left, right) integers."""
        raise NotImplementedError

    def odom_extras(self):
        """More fields for an ``odom`` message (``gyro_deg``; ``truth`` in the simulator)."""
        raise NotImplementedError

    def drive(self, left_deg_per_s, right_deg_per_s):
        """Run the wheels at these speeds until told otherwise. Non-blocking; the server calls
        it holding its state lock, so a stop cannot come in between."""
        raise NotImplementedError

    def stop(self):
        """Every motor off, now. Thread-safe, from any thread, at any time; never blocks for
        long: it is the safety stop."""
        raise NotImplementedError

    def run_for_degrees(self, left_deg_per_s, right_deg_per_s, degrees, cancelled, guard):
        """MoveTank.on_for_degrees: the faster wheel turns ``degrees``; blocks until done.

        Starts motors only while holding ``guard`` (the server's state lock) and after
        checking ``cancelled()``, so a stop cannot slip in between; checks ``cancelled()``
        while running. Returns "completed", "cancelled", "stalled" (at a wall) or "timeout".
        """
        raise NotImplementedError

    def scan(self, cancelled, guard):
        """One turret sweep; blocks until done, with the same ``cancelled``/``guard`` rules.

        Returns a dict of ``angles_deg``, ``measured_deg``, ``values`` (raw: IR proximity
        0-100 or centimetres), ``counts`` and ``times`` per reading (optionally ``truth``),
        or None when cancelled.
        """
        raise NotImplementedError

    def status(self):
        """A dict of ``battery_v`` and ``devices`` (what was found on which port)."""
        raise NotImplementedError

    def close(self):
        """Stop and release the devices."""
        raise NotImplementedError
