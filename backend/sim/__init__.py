"""The simulated EV3 and its worlds: labyrinth images, drive, encoders and range sensors."""
