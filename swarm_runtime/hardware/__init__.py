"""Flying real drones: pose sources (motion capture, MAVLink estimates), command sinks (Crazyflie,
MAVLink), the hardware file, and a fake MAVLink vehicle for rehearsals and tests."""
