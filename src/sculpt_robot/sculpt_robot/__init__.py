"""The robot side of the SculptDiff cell: simulated clay and cameras, driver, sculpt loop."""
