"""Package data: the reference configuration and DBC files (canonical copies; dbc/ and config/ link here)."""
