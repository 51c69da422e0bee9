"""The robot-link interface and its implementations (simulator, EV3, log replay)."""
