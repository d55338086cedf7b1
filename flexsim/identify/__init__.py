"""Calibration to a rig: excitation, frequency responses from logs, grey-box identification with mujoco.sysid."""
