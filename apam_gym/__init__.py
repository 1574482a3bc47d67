"""apam_gym: Gymnasium environments for compliant truss robots built from APAMs."""

__version__ = "0.1.0"
