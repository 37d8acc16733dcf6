"""Commissioning tools of the cameras."""
