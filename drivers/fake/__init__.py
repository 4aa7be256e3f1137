"""Fake serial backends: emulated devices on pseudo-terminals that speak the real bytes.

They are a product feature, not test scaffolding: the bench, CI and anyone bringing up a robot run the real
drivers (and dynamixel-sdk) against them through a /dev/pts path.
"""
