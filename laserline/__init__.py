"""laserline: depth estimation guided by one horizontal laser line (Liao et al., ICRA 2017)."""

__version__ = "0.1.0"
