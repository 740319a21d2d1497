"""Sensor models and readings."""
