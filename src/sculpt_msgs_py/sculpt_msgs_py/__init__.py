"""The one place where sculpt_msgs / sensor_msgs messages meet numpy."""
