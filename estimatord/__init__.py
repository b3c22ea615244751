"""estimatord: real-time vehicle mass and road-gradient estimation on SocketCAN (supervised PEA)."""

__version__ = "0.1.0"
