"""Rig hardware I/O: the OCM/1 board line protocol and the EBIMU IMU stream (pure, port-free)."""
