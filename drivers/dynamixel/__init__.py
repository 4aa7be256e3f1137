"""Dynamixel Protocol 2.0 motors (XM430-W350): control table, packet codec, port handler and the bus driver."""
