"""Calibration of sensors and model constants from measured data."""
