#!/usr/bin/env python3
"""The EV3 agent: drives the robot and scans for the SLAM server (README.md says how to run it).

    python3 ev3_agent.py --port 8765 --token TOKEN [--config robot.json] [flags]
    .venv/bin/python ev3_agent/ev3_agent.py --hardware sim --world sim_worlds/arena.yaml \
        --port 8765 --token TOKEN

The brick only drives and scans; SLAM runs on the server. Python 3.5 (ev3dev
stretch), the standard library and python-ev3dev2 only.
"""

import argparse
import ipaddress
import logging
import os
import signal
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import agent_config  # noqa: E402  (after the path fix, so it runs from any folder)
import agent_protocol  # noqa: E402
import agent_server  # noqa: E402


def build_parser():
    parser = argparse.ArgumentParser(
        description="EV3 agent for the SLAM dashboard: drives, scans, streams telemetry."
    )
    add = parser.add_argument
    defaults = agent_config.DEFAULTS
    add("--config", help="JSON file with settings (see config.example.json); flags win")
    add("--host", help="address to listen on (default %s: every interface; 127.0.0.1: "
        "this machine only)" % defaults["host"])
    add("--port", type=int, help="TCP port (default %d)" % defaults["port"])
    add("--token", help="shared secret the server must send first, at least %d characters "
        "(or EV3_AGENT_TOKEN; none: a random one, printed at start)"
        % agent_config.MIN_TOKEN_CHARS)
    add("--hardware", choices=("ev3dev", "sim"), help="real motors (default) or the simulator")
    add("--world", help="sim only: world YAML, e.g. sim_worlds/arena.yaml")
    add("--sim-speed", dest="sim_speed", type=float, help="sim only: simulated s per real s")
    add("--sim-seed", dest="sim_seed", type=int, help="sim only: noise seed")
    add("--left-port", dest="left_port", help="left drive motor (default outA)")
    add("--right-port", dest="right_port", help="right drive motor (default outB)")
    add("--turret-port", dest="turret_port", help="turret medium motor (default outC)")
    add("--wheel-diameter-m", dest="wheel_diameter_m", type=float, help="default 0.056")
    add("--axle-track-m", dest="axle_track_m", type=float, help="wheel to wheel, default 0.12")
    add("--turret-gear-ratio", dest="turret_gear_ratio", type=float,
        help="motor degrees per turret degree (default 1)")
    add("--sensor", choices=("ir", "ultrasonic"), help="range sensor on the turret (default ir)")
    add("--sensor-port", dest="sensor_port", help="in1..in4 (default: first one found)")
    add("--gyro", action="store_true", default=None, help="read a gyro sensor as well")
    add("--gyro-port", dest="gyro_port", help="in1..in4 (default: first one found)")
    add("--deadman-s", dest="deadman_s", type=float,
        help="stop the motors when nothing arrives for this long while moving (default 1.0)")
    add("--log-level", default="INFO", help="DEBUG, INFO, WARNING")
    return parser


def make_hardware(config):
    if config["hardware"] == "sim":
        import hardware_sim

        return hardware_sim.SimHardware(config)
    import hardware_ev3dev

    return hardware_ev3dev.EV3DevHardware(config)


def is_loopback(host):
    """Whether only this machine can reach ``host`` (127.x, ::1, localhost)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:  # a host name: assume the network can reach it
        return False


def announce_token(token):
    """Print a token the agent made, once, where the user starting it sees it (stderr)."""
    sys.stderr.write(
        "ev3_agent: no token was given; this run's token is\n\n    %s\n\n"
        "Give it to the server (the dashboard's EV3 panel). It changes at every start: "
        "to keep one, pass --token or set EV3_AGENT_TOKEN (README.md, section 5).\n" % token
    )
    sys.stderr.flush()


def announce_address(host, port):
    """Warn, when the network can reach the agent, that the token is all that guards it."""
    if not is_loopback(host):
        where = "every network this brick is on" if host in ("0.0.0.0", "") else host
        logging.warning(
            "listening on %s:%d (%s): anyone there who has the token can drive the robot; "
            "--host 127.0.0.1 keeps it to this machine",
            host,
            port,
            where,
        )


def main(argv=None):
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=getattr(logging, args.log_level.upper(), logging.INFO),
        format="%(asctime)s %(levelname)s %(message)s",
    )
    overrides = dict(vars(args))
    for key in ("config", "log_level"):
        overrides.pop(key)
    if overrides.get("token") is None:
        overrides["token"] = os.environ.get("EV3_AGENT_TOKEN")
    try:
        config = agent_config.load_config(args.config, overrides)
    except (agent_config.ConfigError, OSError) as error:
        sys.stderr.write("ev3_agent: %s\n" % error)
        return 2
    if config["token"] is None:
        config["token"] = agent_config.new_token()
        announce_token(config["token"])
    hardware = make_hardware(config)
    agent = agent_server.Agent(hardware, config)
    port = agent.bind(config["host"], config["port"])

    def on_signal(signum, frame):
        agent.shutdown()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    logging.info("hardware %s, protocol %d", hardware.name, agent_protocol.PROTOCOL_VERSION)
    announce_address(config["host"], port)
    sys.stdout.write("LISTENING %d on %s\n" % (port, config["host"]))
    sys.stdout.flush()
    try:
        agent.serve_forever()
    finally:
        hardware.stop()
        hardware.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
