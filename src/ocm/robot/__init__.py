"""Continuum manipulator: kinematics, statics, FK/IK."""
