"""The edges: CAN codec, buses, recorded logs, persisted state."""
