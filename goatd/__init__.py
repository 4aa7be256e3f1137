"""goatd: the onboard runtime of the GOAT compliant, shape-morphing robot."""

__version__ = "0.1.0"
