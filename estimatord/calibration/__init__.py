"""Calibration from drives of known mass: the fit (``estimatord calibrate``), its file and its application."""
