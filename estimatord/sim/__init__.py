"""The plant simulator and named scenarios (truth + physical signals + CAN traffic)."""
